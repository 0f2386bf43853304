"""Pure mathematics of shape-only formation control (numpy, scipy, stdlib; no I/O).

Huang, Yu, Wu, *Control of Multi-Agent Formations with Only Shape Constraints*, with the
slips fixed as in DESIGN.md §1. Modules: ``graph`` (rigidity, triangular complement),
``rigidity`` (r, R, L), ``shapes``, ``scales`` (s_c*, s*, D_hat), ``laws`` (weights and
velocities), ``control`` (FormationLaw), ``simulate``, ``metrics``, ``gains`` (Pi),
``localization`` (bearing-only target localisation), ``advice`` (start-up gain advice)
and ``rigid`` (rigid graphs beyond minimal ones). The studies of docs/RIGIDITY.md keep their
own mathematics (enumerating minimally rigid graphs, batched runs) in studies/rigidity/.
"""

from shapeform.formation.control import FormationLaw, LawSpec
from shapeform.formation.errors import (
    CollinearError,
    FinalScaleUnreachableError,
    FormationError,
    GraphError,
    NotMinimallyRigidError,
    NotRigidError,
    ShapeError,
    UnrealizableShapeError,
)
from shapeform.formation.graph import FormationGraph, build_graph, henneberg_graph

__all__ = [
    "FormationLaw",
    "LawSpec",
    "FormationGraph",
    "build_graph",
    "henneberg_graph",
    "FormationError",
    "GraphError",
    "NotMinimallyRigidError",
    "NotRigidError",
    "ShapeError",
    "CollinearError",
    "UnrealizableShapeError",
    "FinalScaleUnreachableError",
]
