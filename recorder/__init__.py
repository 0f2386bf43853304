"""The recorder and replay processes (DESIGN.md §2 "recorder"): every bus sample into one
MCAP file (``shapeform record``), and a recording back onto a bus (``shapeform replay``).

Modules: `core` (Recorder: a queue and a writer thread, no bus), `process` (``shapeform
record``, with `classify` and `header`: what a key carries and a payload's header says),
`replay` (``shapeform replay``), `errors`. The file format itself is ``recording``.
"""

from shapeform.recorder.core import Recorder, RecorderStats
from shapeform.recorder.errors import RecorderError

__all__ = ["Recorder", "RecorderStats", "RecorderError"]
