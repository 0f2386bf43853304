"""Analysis of recorded runs (``shapeform analyze``): the recording read back into the
scenario's samples, the same metrics as ``simulate`` and ``up``, plots and CSV.

Modules: `recording` (a run file -> the rebuilt scenario and its State/Gains/Estimate
messages per tick), `metrics` (z(k) -> ``formation`` metrics, the target figures),
`plots` (one PNG, matplotlib Agg), `export` (CSV time series), `errors`. The mathematics
is ``formation``'s; nothing here re-derives it.
"""

from shapeform.app.analysis.errors import AnalysisError
from shapeform.app.analysis.metrics import Analysis, analyze_run
from shapeform.app.analysis.recording import Recording, check_recording_path, load_recording

__all__ = [
    "AnalysisError",
    "Analysis",
    "analyze_run",
    "Recording",
    "load_recording",
    "check_recording_path",
]
