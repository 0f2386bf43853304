"""The paper's experiment E4 (§7.3), examined: docs/E4.md and docs/e4/.

``python -m studies.e4`` (:mod:`studies.e4.cli`) runs :mod:`studies.e4.study` (the
computation) and :mod:`studies.e4.plots` (the figures).
"""

__all__: list[str] = []
