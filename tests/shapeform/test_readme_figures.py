"""Every figure README.md quotes from a generated page is in that page (issue 14): when a
benchmark rewrites docs/PERFORMANCE.md, docs/RELIABILITY.md, docs/FLIGHTS.md, docs/MISSIONS.md,
docs/RIGIDITY.md, docs/CONSENSUS.md or docs/e4/,
this fails until the README says the same (README's "22 000x" against the page's 32,982x,
"< 10" agents against 0, localizer times of another run: the drift this catches)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
README = (ROOT / "README.md").read_text(encoding="utf-8")


def _plain(text: str) -> str:
    """Thousands separators and markdown emphasis removed, whitespace collapsed."""
    text = re.sub(r"(?<=\d),(?=\d{3})", "", text).replace("**", "")
    return " ".join(text.split())


def _e4(case: str, axis: str, key: str) -> float:
    summary = json.loads((ROOT / "docs" / "e4" / "summary.json").read_text())
    row = next(c for c in summary["comparisons"] if c["case"] == case and c["axis"] == axis)
    return row[key] if "." not in key else row[key.split(".")[0]][key.split(".")[1]]


#: (what README says, the generated page, what the page says)
QUOTED = [
    ("26,152x faster than the dense literal", "PERFORMANCE.md", "dense / sparse = 26,152"),
    ("(zero loss at 50k msg/s offered, 73,676 msg/s at 80k)", "PERFORMANCE.md",
     "| recorder zero-loss msg/s | 73,676 | zero loss at 50k msg/s offered"),
    ("(zero loss at 50k msg/s offered, 73,676 msg/s at 80k)", "PERFORMANCE.md",
     "| 50000 | 49,951 | 49,942 | 150000 | 150000 | 0 | yes |"),
    ("(0.392 ms at n = 1000", "PERFORMANCE.md",
     "| w per evaluation, n = 1000 (ms, sparse) | 0.392 |"),
    ("localizer (0.705 ms for 10 sensors)", "PERFORMANCE.md", "10 sensors (ms) | 0.705 |"),
    ("start-up (2.23 s)", "PERFORMANCE.md", "first State of tick 0, n = 4 (s) | 2.23 |"),
    ("agent RSS (57 MB", "PERFORMANCE.md", "(MB, at n = 50) | 57 | <= 60 MB | yes |"),
    ("1.55 / 1.48 / 1.43x", "PERFORMANCE.md", "| agent / floor = 1.55 |"),
    ("1.55 / 1.48 / 1.43x", "PERFORMANCE.md", "| agent / floor = 1.48 |"),
    ("1.55 / 1.48 / 1.43x", "PERFORMANCE.md", "| agent / floor = 1.43 |"),
    ("(494 ticks/s against 1000", "PERFORMANCE.md", "| lockstep ticks/s, n = 4 | 494 |"),
    ("one process per agent (47.2)", "PERFORMANCE.md", "| lockstep ticks/s, n = 20 | 47.2 |"),
    ("764 with all agents in one process", "PERFORMANCE.md",
     "| lockstep ticks/s, n = 4, all agents in one process | 764 |"),
    ("(238 ticks/s against 200)", "PERFORMANCE.md",
     "| lockstep ticks/s, n = 20, all agents in one process | 238 | >= 200 ticks/s | yes |"),
    ("(p99 13.3 ms", "PERFORMANCE.md", "n = 10 at 50 Hz (ms) | 13.3 |"),
    ("5.09 ms with the 10 agents in one process", "PERFORMANCE.md",
     "10 agents per process (ms) | 5.09 |"),
    ("20 Hz capacity (10 agents", "PERFORMANCE.md", "missed ticks at 20 Hz | 10 |"),
    ("10 in consensus mode too", "PERFORMANCE.md", "zero missed ticks at 20 Hz | 10 | reported"),
    ("10 in consensus mode", "PERFORMANCE.md", "zero missed ticks at 20 Hz | 10 | reported"),
    ("30 with 5 agents per process", "PERFORMANCE.md",
     "5 agents per process: largest n, zero missed ticks at 20 Hz | 30 |"),
    ("30 agents without a missed tick with 5 per process against 10", "PERFORMANCE.md",
     "zero missed ticks at 20 Hz | 30 | n >= 50 | NO | one process per agent, same run: 10 |"),
    ("50 with the fleet in two processes", "PERFORMANCE.md",
     "2 agent processes: largest n, zero missed ticks at 20 Hz | 50 |"),
    ("50 without a missed tick with the fleet in two processes", "PERFORMANCE.md",
     "2 agent processes: largest n, zero missed ticks at 20 Hz | 50 |"),
    ("50 hosted in two processes", "PERFORMANCE.md",
     "2 agent processes: largest n, zero missed ticks at 20 Hz | 50 |"),
    ("3.37 ms at n = 4 one agent per process", "PERFORMANCE.md",
     "| 4 | 494 | 532, 493, 494 | 6.77e+03 | 0.0729 | 3.37 |"),
    ("Gains come 5.7-6.5 ms after the last State", "PERFORMANCE.md", "| 6.54 / 8.4 |"),
    ("Gains come 5.7-6.5 ms after the last State", "PERFORMANCE.md", "| 5.72 / 7.43 |"),
    ("(1.0-1.1 ms with the agents in one process)", "PERFORMANCE.md", "| 1.02 / 2.2 |"),
    ("(1.0-1.1 ms with the agents in one process)", "PERFORMANCE.md", "| 1.12 / 1.96 |"),
    ("0.652 / 0.705 / 0.816 ms for 3", "PERFORMANCE.md", "| ml_estimate | 3 | 0.652 |"),
    ("0.652 / 0.705 / 0.816 ms for 3", "PERFORMANCE.md", "| ml_estimate | 100 | 0.816 |"),
    ("fuzzing (13,682", "RELIABILITY.md", "| total | 13682 |"),
    ("1,213 more", "RELIABILITY.md", ": 1213 garbage payloads"),
    ("57 bad scenario files", "RELIABILITY.md", "on 57 bad files"),
    ("29 of 359,153 ticks missed", "RELIABILITY.md", "| 29 of 359153 (0.01 %) |"),
    ("29 faults", "RELIABILITY.md", "| faults | 29 ("),
    ("(0 of 1,000 forged puts", "RELIABILITY.md", "| agent-1 puts on gains | 1000 | 0 delivered |"),
    ("(41.87 s in docs/FLIGHTS.md", "FLIGHTS.md", "ready to arm in 41.87 s"),
    ("median was 4.3e-4 on PX4", "FLIGHTS.md", "| 4.3e-04 / 9.9e-04 |"),
    ("against 2.0e-4 on ArduCopter", "FLIGHTS.md", "| 2.0e-04 / 9.9e-04 |"),
    ("reaches 4 of 4 waypoints", "MISSIONS.md", "| waypoints reached | 4 of 4, at"),
    ("by at most 1.2e-13 m/s", "MISSIONS.md", "| 1.2e-13 / "),
    ("each waypoint is at most 2.8e-12", "MISSIONS.md", "| 2.8e-12, "),
    ("12 of 50 came closer than 1 m", "MISSIONS.md", "| without the filter | 12 of 50 |"),
    ("0 of 50 with it (closest pair 1.004 m)", "MISSIONS.md",
     "| with the filter | 0 of 50 | 1.004 |"),
    ("(worst: scale 0.0299%, J 0.723%)", "CONSENSUS.md", "(worst: scale 0.0299%, J 0.723%)"),
    ("at n = 50 78.0 received against 16.6", "CONSENSUS.md",
     "| 50 | 274 | 259 | 2589 | 8171 | 2 / 533 | 16.6 / 12445 |"),
    ("took 41.72 ms (p50)", "CONSENSUS.md",
     "| lockstep | consensus (R=3) | 100 | 1.02 / 1.00 / 4.10 | 283 / 260 / 2592 | 0.00 | "
     "41.72 / "),
    ("against 13.54 ms", "CONSENSUS.md",
     "| lockstep | coordinator | 100 | 1.02 / 1.00 / 0.00 | 283 / 258 / 0 | 1.00 | 13.54 / "),
    ("(2258 of 3000 commands", "CONSENSUS.md", "2258 of 3000 commands missing or held"),
    ("1 round: 17)", "CONSENSUS.md", "17 of 3000 commands missing or held"),
    ("(6 and 0 of 1200)", "CONSENSUS.md", "6 of 1200 commands missing or held"),
    ("in 100%, 88%, 75% of instances", "RIGIDITY.md", "100%, 88%, 75% with 5 redundant edges"),
    ("against 42%, 33%, 8% for the", "RIGIDITY.md", "42%, 33%, 8% of instances"),
    ("in 92%, 88%, 71%", "RIGIDITY.md", "92%, 88%, 71% (k = 5)"),
    ("against 12%, 12%, 4%", "RIGIDITY.md", "12%, 12%, 4% (minimal"),
    ("in 96%, 71%, 54% against 21%, 8%, 12%", "RIGIDITY.md", "21%, 8%, 12% against 96%, 71%, 54%"),
    ("of 5,391,652 comparable pairs", "RIGIDITY.md", "Of 5,391,652 comparable pairs"),
    ("49.8% are counterexamples, in all 46 instances", "RIGIDITY.md", "46 of the 46 instances"),
    ("between -0.191 and +0.012", "RIGIDITY.md", "n = 10: -0.191 ["),
]  # fmt: skip


@pytest.mark.parametrize("said, page, source", QUOTED, ids=[q[0] for q in QUOTED])
def test_readme_quotes_the_generated_page(said: str, page: str, source: str) -> None:
    assert _plain(said) in _plain(README), said
    assert _plain(source) in _plain((ROOT / "docs" / page).read_text(encoding="utf-8")), source


def test_readme_e4_figures_are_the_summary_json() -> None:
    assert f"only {round(100 * _e4('unit-free', 'time', 'dos_theta'))}% of the time" in README
    assert f"after {_e4('unit-free', 'time', 'dos_theta_lost_at'):.2f} s" in README
    assert f"({_e4('unit-free', 'path', 'dos_theta'):.0%} of it)" in README
    far = _e4("unit-free", "time", "det_i.far")
    assert f"({100 * far:.1f}% of the time" in README
