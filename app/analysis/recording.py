"""A run file read back for analysis: the scenario it ran, and its messages per tick.

The scenario is rebuilt from the stored TOML and the stored command-line overrides
(metadata ``shapeform.scenario``) and must reproduce the stored hash. Every bus message is
decoded strictly (``protocols.codec.decode_message``); what cannot be used is counted,
never raised: ``malformed`` (not a valid message of its key's type), ``foreign_scenario``
(another scenario hash), ``unknown_agent``, ``unclassified`` (not a shapeform data key),
``foreign_fleet`` (a data key of another fleet).
Of a (tick, agent) State, or a tick's Gains or Estimate, the one received last counts
(lockstep agents re-publish a waiting State).
"""

from __future__ import annotations

import os
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from shapeform.app.analysis.errors import AnalysisError
from shapeform.app.flights import FlightLog
from shapeform.protocols.codec import decode_message
from shapeform.protocols.errors import MessageError
from shapeform.protocols.keys import try_parse_key
from shapeform.protocols.messages import (
    Command,
    Consensus,
    Estimate,
    FlightStatus,
    Gains,
    Message,
    State,
    Status,
)
from shapeform.recording.errors import FleetUnknownError, RecordingError
from shapeform.recording.gaps import GapCounter, GapReport
from shapeform.recording.reader import RunFile, read_run, recorded_fleet
from shapeform.recording.salvage import MAGIC
from shapeform.scenario import Scenario, ScenarioError, parse_scenario

__all__ = ["Recording", "load_recording", "scenario_of", "check_recording_path"]


@dataclass
class Recording:
    """The usable content of one run file."""

    run: RunFile
    scenario: Scenario
    fleet: str
    states: dict[tuple[int, int], State] = field(default_factory=dict)  # (tick, agent)
    gains: dict[int, Gains] = field(default_factory=dict)  # tick
    estimates: dict[int, Estimate] = field(default_factory=dict)  # tick
    by_type: Counter[str] = field(default_factory=Counter)  # usable messages per type name
    dropped: Counter[str] = field(default_factory=Counter)  # reason -> messages
    gaps: GapReport = field(default_factory=lambda: GapReport(()))
    state_log_ns: dict[tuple[int, int], int] = field(default_factory=dict)
    flights: FlightLog = field(init=False)  # the bridge's FlightStatus messages
    tick0_ns: int | None = None  # t_ns of the earliest State of tick 0: the run's time origin
    bridge_state: str | None = None  # the bridge's last Status state ("stopping" at a clean end)
    filtered: set[tuple[int, int]] = field(default_factory=set)  # (tick, agent): safety filter on
    #: consensus mode: each agent's estimate of the tick (its last round), by (tick, agent)
    consensus: dict[tuple[int, int], Consensus] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.flights = FlightLog(self.scenario.n)


def scenario_of(run: RunFile) -> Scenario:
    """The scenario of `run`, rebuilt from its stored text and overrides; the stored hash
    must match. Raises AnalysisError naming what is missing or different."""
    info = run.scenario
    if info is None:
        raise AnalysisError(
            f"{run.path}: no scenario stored (metadata shapeform.scenario is missing)"
        )
    if info.toml_text is None:
        raise AnalysisError(f"{run.path}: the scenario attachment is missing")
    if not info.attachment_intact:
        raise AnalysisError(
            f"{run.path}: the scenario attachment does not match its recorded sha256"
        )
    try:
        scenario = parse_scenario(
            info.toml_text, source=f"{run.path}:scenario.toml", overrides=dict(info.overrides or {})
        )
    except ScenarioError as exc:
        raise AnalysisError(f"{run.path}: the stored scenario does not load: {exc}") from None
    if info.hash and scenario.hash != info.hash:
        why = (
            "the file stores no overrides (it predates them), so the run's command-line "
            "overrides cannot be recovered"
            if info.overrides is None
            else f"overrides {dict(info.overrides)}"
        )
        raise AnalysisError(
            f"{run.path}: the stored scenario rebuilds to hash {scenario.hash}, but the run "
            f"used {info.hash} ({why})"
        )
    return scenario


def _fleet(run: RunFile) -> str:
    try:
        return recorded_fleet(run)
    except (FleetUnknownError, ValueError) as exc:
        raise AnalysisError(str(exc)) from None


def _take(rec: Recording, msg: Message, key_agent: int | None, log_ns: int) -> str | None:
    """Files one decoded message; returns a drop reason, or None when it was kept."""
    if msg.scenario != rec.scenario.hash:
        return "foreign_scenario"
    if isinstance(msg, State):
        if key_agent != msg.agent or not 1 <= msg.agent <= rec.scenario.n:
            return "unknown_agent"
        rec.states[(msg.tick, msg.agent)] = msg
        rec.state_log_ns[(msg.tick, msg.agent)] = log_ns
        if msg.tick == 0 and (rec.tick0_ns is None or msg.t_ns < rec.tick0_ns):
            rec.tick0_ns = msg.t_ns
    elif isinstance(msg, Gains):
        rec.gains[msg.tick] = msg
    elif isinstance(msg, Estimate):
        rec.estimates[msg.tick] = msg
    elif isinstance(msg, FlightStatus):
        rec.flights.add(msg)
    elif isinstance(msg, Command):
        if msg.safety:
            rec.filtered.add((msg.tick, msg.agent))
    elif isinstance(msg, Consensus):
        c = rec.scenario.control
        if msg.round == c.consensus_rounds + (c.consensus_warmup_rounds if msg.tick == 0 else 0):
            rec.consensus[(msg.tick, msg.agent)] = msg
    elif isinstance(msg, Status) and msg.sender == "bridge":
        rec.bridge_state = msg.state
    rec.by_type[type(msg).__name__] += 1
    return None


def collect(rec: Recording) -> Recording:
    """Reads every bus message of `rec.run` into `rec` (log-time order)."""
    gaps = GapCounter()
    derived = {c.topic for c in rec.run.channels if c.derived}
    for m in rec.run.iter_messages(decode=False):
        if m.topic in derived:
            continue
        info = try_parse_key(m.topic)
        if info is None or info.fleet != rec.fleet:
            rec.dropped["unclassified" if info is None else "foreign_fleet"] += 1
            continue
        try:
            msg = decode_message(info.msg_type, m.data)
        except MessageError:
            rec.dropped["malformed"] += 1
            continue
        gaps.observe(msg.sender, msg.boot, msg.seq, key=m.topic)
        reason = _take(rec, msg, info.agent, m.log_time_ns)
        if reason is not None:
            rec.dropped[reason] += 1
    rec.gaps = gaps.report()
    return rec


def check_recording_path(path: str | os.PathLike[str]) -> Path:
    """``path`` if it names a regular file; AnalysisError saying what it is otherwise."""
    p = Path(path)
    if p.is_dir():
        raise AnalysisError(f"{p}: is a directory, not a recording (give the .mcap file)")
    if not p.exists():
        raise AnalysisError(f"{p}: no such recording")
    if not p.is_file():
        raise AnalysisError(f"{p}: not a regular file, not a recording")
    return p


def load_recording(path: str | os.PathLike[str]) -> Recording:
    """Reads `path` (whole or cut) into a `Recording`. Raises AnalysisError for a file that
    is not a shapeform run (or not MCAP at all), or whose records cannot be read."""
    p = check_recording_path(path)
    try:
        run = read_run(p)
    except RecordingError as exc:  # not MCAP; the message names the file
        raise AnalysisError(str(exc)) from None
    except OSError as exc:
        raise AnalysisError(f"{p}: cannot read the recording: {exc.strerror or exc}") from None
    if run.size_bytes < len(MAGIC):
        raise AnalysisError(f"{p}: {run.size_bytes} bytes, too short to be an MCAP recording")
    rec = Recording(run=run, scenario=scenario_of(run), fleet=_fleet(run))
    try:
        return collect(rec)
    except RecordingError as exc:  # a record that became unreadable after the file was opened
        raise AnalysisError(str(exc)) from None
