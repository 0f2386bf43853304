"""Issue 21, measured: rigid graphs beyond minimal ones, and the paper's topology conjecture
(docs/RIGIDITY.md, data in docs/rigidity/).

``python -m studies.rigidity`` (:mod:`studies.rigidity.cli`). The mathematics only these
studies use lives here too: :mod:`studies.rigidity.laman` (enumerating minimally rigid
graphs) and :mod:`studies.rigidity.batch` (many graphs' runs at once); the runs are
:mod:`studies.rigidity.rigid` and :mod:`studies.rigidity.topology`, their statistics
:mod:`studies.rigidity.stats`, data files :mod:`studies.rigidity.data`, the report
:mod:`studies.rigidity.report`, the page :mod:`studies.rigidity.page` and its figures
:mod:`studies.rigidity.plots`.
"""

__all__: list[str] = []
