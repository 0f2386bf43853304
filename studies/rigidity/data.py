"""The studies' data files under docs/rigidity/ (written by the runs, read by the page).

* ``topology-runs.csv.gz``: one row per run (n, instance, graph, |G'|, outcome, J, time to
  converge, routes, final errors and scale); ``topology.json``: the plan, the machine's
  load, the instances, the sampled graphs, the per-instance and per-n statistics, the
  counterexamples (with their scenario files) and their ODE cross-check;
  ``counterexamples/*.toml``: the strongest ones as scenarios.
* ``rigid-runs.csv``: one row per run of the rigid-graph study; ``rigid.json``: the plan,
  the load, the cross-check against FormationLaw and the per-(n, k) summary.

Numbers are written with :data:`DIGITS` significant digits (the statistics in the JSON come
from the runs' full precision); gzip output carries no timestamp, so the same data give
the same bytes. Sampled graphs are strings of ``a-b`` pairs, 0-based.
"""

from __future__ import annotations

import csv
import gzip
import io
import json
import os
import time
from pathlib import Path
from typing import Any

__all__ = [
    "DIGITS",
    "TOPOLOGY_COLUMNS",
    "RIGID_COLUMNS",
    "load_snapshot",
    "write_csv",
    "read_csv",
    "write_json",
    "read_json",
    "topology_rows",
]

TOPOLOGY_COLUMNS = (
    "n", "instance", "graph", "gprime", "outcome", "cost_J", "time_to_converge",
    "total_route", "max_route", "shape_error", "similarity_error", "final_scale",
)  # fmt: skip
RIGID_COLUMNS = (
    "n", "instance", "extra", "kind", "rigid_after", "outcome", "cost_J",
    "time_to_converge", "total_route", "shape_error", "similarity_error",
)  # fmt: skip
_INT = {"n", "instance", "graph", "gprime", "extra"}
#: Significant digits of every number in the CSV files.
DIGITS = 7


def load_snapshot() -> dict[str, Any]:
    """The 1/5/15-minute load averages and the CPU count, at the time of the call."""
    one, five, fifteen = os.getloadavg()
    return {
        "loadavg": [round(one, 2), round(five, 2), round(fifteen, 2)],
        "cpus": os.cpu_count(),
        "at": time.strftime("%Y-%m-%d %H:%M:%S"),
    }


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "1" if value else "0"
    if isinstance(value, float):
        return "nan" if value != value else f"{value:.{DIGITS}g}"
    return str(value)


def write_csv(path: Path, columns: tuple[str, ...], rows: list[dict[str, Any]]) -> None:
    """``rows`` as CSV (gzip when ``path`` ends in .gz, with mtime 0: reproducible bytes)."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(columns)
    for row in rows:
        writer.writerow([_cell(row[c]) for c in columns])
    data = buf.getvalue().encode("utf-8")
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".gz":
        with open(path, "wb") as raw, gzip.GzipFile(fileobj=raw, mode="wb", mtime=0) as gz:
            gz.write(data)
    else:
        path.write_bytes(data)


def _parse(column: str, text: str) -> Any:
    if text == "":
        return None
    if column in _INT:
        return int(text)
    if column == "rigid_after":
        return text == "1"
    if column in ("outcome", "kind"):
        return text
    return float(text)


def read_csv(path: Path) -> list[dict[str, Any]]:
    """The rows :func:`write_csv` wrote, typed back."""
    raw = gzip.decompress(path.read_bytes()) if path.suffix == ".gz" else path.read_bytes()
    reader = csv.DictReader(io.StringIO(raw.decode("utf-8")))
    return [{k: _parse(k, v) for k, v in row.items()} for row in reader]


def write_json(path: Path, data: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=1, allow_nan=False) + "\n", encoding="utf-8")


def read_json(path: Path) -> Any:
    return json.loads(path.read_text(encoding="utf-8"))


def topology_rows(results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One CSV row per run from :func:`studies.rigidity.topology.run_instance` results."""
    rows = []
    for res in results:
        for g in range(len(res["gprime"])):
            t = res["time_to_converge"][g]
            rows.append(
                {
                    "n": res["n"],
                    "instance": res["instance"],
                    "graph": g,
                    "gprime": res["gprime"][g],
                    "outcome": res["outcome"][g],
                    "cost_J": res["cost_J"][g],
                    "time_to_converge": None if t != t else t,
                    "total_route": res["total_route"][g],
                    "max_route": res["max_route"][g],
                    "shape_error": res["shape_error"][g],
                    "similarity_error": res["similarity_error"][g],
                    "final_scale": res["final_scale"][g],
                }
            )
    return rows


def results_from_rows(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per-instance column dicts (as :func:`summarise_instance` takes) from CSV rows."""
    by_key: dict[tuple[int, int], dict[str, Any]] = {}
    for row in rows:
        res = by_key.setdefault(
            (row["n"], row["instance"]), {"n": row["n"], "instance": row["instance"]}
        )
        for col in TOPOLOGY_COLUMNS[3:]:
            value = row[col]
            if col == "time_to_converge" and value is None:
                value = float("nan")
            res.setdefault(col, []).append(value)
    return [by_key[k] for k in sorted(by_key)]
