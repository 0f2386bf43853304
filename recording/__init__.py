"""The recording contract (DESIGN.md §3, "MCAP"): what a shapeform run file holds, and how
it is written, read and salvaged. Shared by the recorder process, the live view (replay)
and the analysis, so that none of them imports another's package.

Modules, one job each: `names` (names stored in the file), `writer` (RunWriter over mcap's
Writer: one channel per key, JSON, the scenario stored), `reader` and `salvage` (reading
whole and cut files; the fleet a file recorded), `gaps` (per-sender sequence gaps),
`positions` (the Foxglove position view, from authentic States), `foxglove` (its messages,
on the Foxglove SDK's schemas), `errors` (RecordingError and its subclasses). Nothing here
opens a bus session.
"""

from shapeform.recording.errors import (
    ChannelError,
    CorruptRecordingError,
    NotAnMcapFileError,
    RecordingError,
    WriterStateError,
)
from shapeform.recording.gaps import GapCounter, GapReport
from shapeform.recording.positions import PoseTracker
from shapeform.recording.reader import RunFile, RunMessage, read_run, recorded_fleet
from shapeform.recording.writer import RunWriter

__all__ = [
    "RunWriter",
    "GapCounter",
    "GapReport",
    "PoseTracker",
    "RunFile",
    "RunMessage",
    "read_run",
    "recorded_fleet",
    "RecordingError",
    "ChannelError",
    "CorruptRecordingError",
    "NotAnMcapFileError",
    "WriterStateError",
]
