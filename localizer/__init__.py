"""The bearing-only localizer process: bearings in, target estimates out (DESIGN.md §1, §2).

``grouping`` (bearings by tick, the closing rule), ``estimator`` (ML per tick, fusion over
the run), ``process`` (the bus loop, ``main(config) -> int``).
"""

__all__: list[str] = []
