"""The Python API for notebooks and scripts: the CLI's work as calls that return objects.

::

    import shapeform as sf
    sc = sf.load("paper-e1").replace(gain=0.5)   # a bundled name, a path, or a dict
    r = sf.simulate(sc)                          # shapeform simulate: r.metrics, r.t, r.z
    r.metrics["converged"], r.plot()

- :func:`load` gives a :class:`ScenarioSpec` (the scenario file contract, DESIGN.md §3);
  :meth:`ScenarioSpec.replace` returns an edited copy, validated again.
- :func:`simulate` is ``shapeform simulate``, :func:`scan` is ``shapeform scan``,
  :class:`Recording` is ``shapeform analyze``, :func:`up` is ``shapeform up`` (DESIGN.md §2:
  one OS process per role over Zenoh, started and stopped by PID from a ``with`` block).
  Each result's ``metrics`` is the object the command prints with ``--json``, key for key.

Nothing is computed here: the runs are ``shapeform.app.reference`` (the mathematics is
``shapeform.formation``'s), the plan and launcher of ``shapeform.commands.up`` and
``shapeform.app.analysis``, as the CLI calls them. Bad input raises the package's error
(``ScenarioError`` names the key; every error is a ``shapeform.errors.ShapeformError``);
what the CLI prints as a warning is a ``UserWarning``; figures are matplotlib ``Figure`` objects.
"""

from shapeform.api.fleet import Fleet, FleetError, up
from shapeform.api.runs import Integrator, Recording, Scan, Simulation, scan, simulate
from shapeform.api.scenarios import ScenarioLike, ScenarioSpec, load

__all__ = [
    "load",
    "ScenarioSpec",
    "ScenarioLike",
    "simulate",
    "Simulation",
    "Integrator",
    "scan",
    "Scan",
    "Recording",
    "up",
    "Fleet",
    "FleetError",
]
