"""The reliability campaign (fault injection, fuzzing, bad scenario files, security, soak);
writes docs/RELIABILITY.md from what it measured (rewritten after every section, so a cut
campaign still leaves its finished tables).

Usage: ``.venv/bin/python benchmarks/reliability.py [--repeats N] [--json] [--quick]
[--soak-seconds S] [--only SECTION ...]``. Realtime runs on localhost; every child is killed
by PID (tests/helpers.py). Harnesses: tests/reliability/{campaign,services,soak,fuzz_harness}.py.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from benchmarks.reliability_doc import write_doc  # noqa: E402
from tests.reliability.campaign import FAULTS, Run, run_fault  # noqa: E402
from tests.reliability.services import (  # noqa: E402
    bridge_trials,
    localizer_trial,
    recorder_trial,
    start_localizer,
    up_sigterm_trial,
)
from tests.reliability.soak import soak  # noqa: E402

__all__ = ["main"]

E1 = REPO / "scenarios" / "paper-e1.toml"
E4 = REPO / "scenarios" / "paper-e4.toml"
#: Slower gain (converges in ~11 s instead of 2.8 s) so that faults land while the formation moves.
FAULT_ARGS = ("--mode", "realtime", "--duration", "30", "--gain", "0.25")
FAULT_WINDOW_S = (1.0, 12.0)
TRIALS_PER_RUN = 4
SECTIONS = ("fuzz", "scenarios", "security", "faults", "services", "bridge", "soak")


def _log(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def faults(repeats: int, rng: random.Random, only: list[str] | None = None) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for fault in only or FAULTS:
        runs = []
        for _ in range(math.ceil(repeats / TRIALS_PER_RUN)):
            r = run_fault(
                E1,
                FAULT_ARGS,
                fault,
                trials=TRIALS_PER_RUN,
                rng=rng,
                window=FAULT_WINDOW_S,
                log=_log,
            )
            runs.append({**r, "trials": [vars(t) for t in r["trials"]]})
        out[fault] = runs
    return out


def localizer_ab(
    repeats: int, rng: random.Random, tmp: Path, *, loaded: bool
) -> dict[str, list[dict[str, Any]]]:
    """The localizer restarted ``repeats`` times at its default lower priority
    (shapeform.cli.yield_cpu) and ``repeats`` times at the launcher's
    (SHAPEFORM_SERVICE_NICE=0), alternately in one E4 run. ``loaded``: meanwhile a second fleet
    (the soak's 10 agents at 20 Hz, no faults) shares the machine, as in the first campaign."""
    suffix = "_loaded" if loaded else ""
    out: dict[str, list[dict[str, Any]]] = {
        f"localizer{suffix}": [],
        f"localizer{suffix}_nice0": [],
    }
    span = 16 * repeats + 20
    load = None
    if loaded:
        (tmp / "load").mkdir(exist_ok=True)
        load = threading.Thread(
            target=soak,
            args=(tmp / "load",),
            daemon=True,
            kwargs={
                "n": 10,
                "rate_hz": 20,
                "seconds": span + 60.0,
                "fault_every_s": 1e9,
                "log": lambda _line: None,
            },
        )
        load.start()
        time.sleep(20.0)  # the load fleet's start-up
    with Run(E4, ("--mode", "realtime", "--duration", str(span)), fleet=f"rel-loc{suffix}") as run:
        start_localizer(run)
        run.wait_tick(5, timeout=120)
        for k in range(2 * repeats):
            name = f"localizer{suffix}" + ("" if k % 2 == 0 else "_nice0")
            env = None if k % 2 == 0 else {"SHAPEFORM_SERVICE_NICE": "0"}
            out[name].append(localizer_trial(run, rng, env=env))
            _log(f"  {name}: {out[name][-1]}")
    if load is not None:
        load.join(timeout=span + 300)
    return out


def services(repeats: int, rng: random.Random, tmp: Path) -> dict[str, Any]:
    out: dict[str, Any] = {"recorder": [], "up": []}
    out.update(localizer_ab(repeats, rng, tmp, loaded=False))
    out.update(localizer_ab(repeats, rng, tmp, loaded=True))
    with Run(
        E1, ("--mode", "realtime", "--duration", str(7 * repeats + 20)), fleet="rel-rec"
    ) as run:
        run.wait_tick(5)
        for k in range(repeats):
            out["recorder"].append(recorder_trial(run, tmp / f"rec-{k}.mcap", rng))
            _log(f"  recorder: {out['recorder'][-1]}")
    for k in range(repeats):
        out["up"].append(up_sigterm_trial(E1, tmp / f"up-{k}", rng))
        _log(f"  up SIGTERM: {out['up'][-1]}")
    return out


def fuzz() -> dict[str, Any]:
    from tests.reliability import test_fuzz as tf
    from tests.reliability.extremes import effects
    from tests.reliability.test_recorder_fuzz import fuzz_recorder

    out: dict[str, Any] = {}
    for role in tf.roles(tf._STREAM):
        t0 = time.monotonic()
        baseline = role.decision()
        tally = tf._fuzz_role(role)  # counts crashes, uncounted payloads, moved decisions
        out[role.name] = {
            "payloads": tally.payloads,
            "rejects": role.inbox.counts(),
            "crashes": tally.crashes,
            "uncounted": tally.uncounted,
            "influenced": tally.changed,
            "first_failures": tally.first,
            "ends_at_baseline": role.decision() == baseline,
            "seconds": time.monotonic() - t0,
        }
    out["extremes"] = effects(tf._STREAM)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.monotonic()
        out["recorder"] = {
            **fuzz_recorder(Path(tmp) / "fuzz.mcap"),
            "seconds": time.monotonic() - t0,
        }
    return out


def _bad_cases() -> list[tuple[str, str | None]]:
    from tests.scenario.test_limits import BOUNDED
    from tests.scenario.test_loader import BAD, GOOD

    extra = [
        (
            "non-rigid graph",
            GOOD.replace("agents = 4", "agents = 5")
            .replace("[4,1]]", "[4,1],[2,4],[5,1]]")
            .replace("[0,2]]", "[0,2],[3,3]]")
            .replace("[3,3,3,2,3]", "[3,3,3,2,3,3,3]"),
        ),
        ("zero rate", GOOD.replace("rate_hz = 50", "rate_hz = 0")),
        ("negative speed", GOOD.replace("max_speed = 2.0", "max_speed = -1.0")),
    ]
    bounded = [(f"size: {label}", text) for label, text, _ in BOUNDED]
    return [(label, text) for label, text, _ in BAD] + bounded + extra + [("missing file", None)]


def scenarios(tmp: Path) -> list[dict[str, Any]]:
    rows = []
    for k, (label, text) in enumerate(_bad_cases()):
        path = tmp / f"bad-{k}.toml"
        if text is not None:
            path.write_text(text, encoding="utf-8")
        proc = subprocess.run(
            [sys.executable, "-m", "shapeform", "simulate", str(path), "--json"],
            cwd=REPO,
            capture_output=True,
            text=True,
            timeout=120,
        )
        message = proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else ""
        rows.append(
            {
                "case": label,
                "code": proc.returncode,
                "message": message.replace(str(path), "FILE"),
                "traceback": "Traceback" in proc.stderr,
            }
        )
    return rows


def security(tmp: Path) -> dict[str, Any]:
    from shapeform.app.secure import prepare_secure
    from shapeform.protocols.keys import cmd_key, gains_key, state_key
    from shapeform.runtime.bus import open_session
    from shapeform.runtime.config import BusConfig
    from shapeform.runtime.errors import BusOpenError

    from tests.helpers import Child, start_router
    from tests.helpers import spawn as _spawn
    from tests.reliability.test_security import FLEET, FORGERIES, _forge, _recorder_puts

    children: list[Child] = []

    def spawner(cmd: list[str], *, timeout: float, **kw: Any) -> Child:
        children.append(_spawn(cmd, timeout=timeout, **kw))
        return children[-1]

    out: dict[str, Any] = {}
    try:
        (tmp / "sec").mkdir(parents=True, exist_ok=True)
        sec = prepare_secure(tmp / "sec", fleet=FLEET, n_agents=4)
        _, endpoint = start_router(spawner, extra_args=sec.router_args())
        connected = {"no credentials": 0, "wrong password": 0}
        attempts = 20
        for _ in range(attempts):
            for name, cfg in (
                ("no credentials", BusConfig(mode="client", connect=(endpoint,))),
                (
                    "wrong password",
                    BusConfig(mode="client", connect=(endpoint,), user="agent-1", password="wrong"),
                ),
            ):
                try:
                    with open_session(cfg):
                        connected[name] += 1
                except BusOpenError:
                    pass
        out["login"] = {
            name: {"attempts": attempts, "connected": c} for name, c in connected.items()
        }
        targets = {
            "agent-2 state": state_key(FLEET, 2),
            "gains": gains_key(FLEET),
            "agent-2 cmd": cmd_key(FLEET, 2),
        }
        got = _forge(endpoint, sec.secrets_dir, "agent-1", targets, control=state_key(FLEET, 1))
        out["forgery"] = {name: {"attempts": FORGERIES, "delivered": got[name]} for name in targets}
        out["forgery"]["agent-1 own state (control)"] = {
            "attempts": FORGERIES,
            "delivered": got["control"],
        }
        rec_targets = {
            "agent-1 state": state_key(FLEET, 1),
            "gains": gains_key(FLEET),
            "agent-1 cmd": cmd_key(FLEET, 1),
        }
        got = _recorder_puts(endpoint, sec.secrets_dir, rec_targets)
        out["recorder"] = {
            name: {"attempts": FORGERIES, "delivered": got[name]} for name in rec_targets
        }
        out["recorder"]["agent-2 own state, in between (control)"] = {
            "attempts": FORGERIES,
            "delivered": got["control"],
        }
    finally:
        for child in children:
            child.close()
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=20, help="trials per fault (default 20)")
    ap.add_argument("--json", action="store_true", help="also print the results as one JSON object")
    ap.add_argument("--quick", action="store_true", help="4 trials per fault, a 60 s soak")
    ap.add_argument(
        "--soak-seconds", type=float, default=1800.0, help="soak length, s (default 1800)"
    )
    ap.add_argument("--only", nargs="*", choices=SECTIONS, help="run only these sections")
    ap.add_argument(
        "--fault",
        action="append",
        choices=list(FAULTS),
        help="with --only faults: run only this fault (repeatable); the others' results are kept",
    )
    ap.add_argument("--out", type=Path, default=REPO / "docs" / "RELIABILITY.md")
    ap.add_argument(
        "--doc-only",
        action="store_true",
        help="rewrite the page from its JSON (docs/RELIABILITY.json) without measuring",
    )
    ap.add_argument("--seed", type=int, default=2026)
    args = ap.parse_args(argv)
    repeats = 4 if args.quick else args.repeats
    soak_s = 60.0 if args.quick else args.soak_seconds
    rng = random.Random(args.seed)
    results: dict[str, Any] = {
        "repeats": repeats,
        "started": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "fault_setup": {
            "trials_per_run": TRIALS_PER_RUN,
            "window_s": list(FAULT_WINDOW_S),
            "args": list(FAULT_ARGS),
        },
    }
    json_path = args.out.with_suffix(".json")
    if args.doc_only:
        write_doc(json.loads(json_path.read_text()), args.out)
        return 0
    if json_path.exists():  # dated earlier runs (benchmarks/reliability_history.py) stay
        results["earlier_runs"] = json.loads(json_path.read_text()).get("earlier_runs", [])
    if json_path.exists() and args.only:
        old = json.loads(json_path.read_text())
        results.update({k: v for k, v in old.items() if k in SECTIONS})
        results["seconds"] = old.get("seconds", {})
        results["load"] = old.get("load", {})
        results["ran"] = old.get("ran", {})
        results["started"] = old.get("started", results["started"])  # the whole campaign's start
    with tempfile.TemporaryDirectory() as tmp:
        for section in args.only or SECTIONS:
            t0 = time.monotonic()
            load0 = os.getloadavg()[0]
            results.setdefault("ran", {})[section] = time.strftime(
                "%Y-%m-%d %H:%M UTC", time.gmtime()
            )
            _log(f"== {section}")
            if section == "faults":
                results["faults"] = {
                    **results.get("faults", {}),
                    **faults(repeats, rng, args.fault),
                }
            elif section == "services":
                results["services"] = services(repeats, rng, Path(tmp))
            elif section == "bridge":
                results["bridge"] = bridge_trials(E1, Path(tmp) / "bridge", rng, trials=repeats)
            elif section == "fuzz":
                results["fuzz"] = fuzz()
            elif section == "scenarios":
                results["scenarios"] = scenarios(Path(tmp))
            elif section == "security":
                results["security"] = security(Path(tmp))
            elif section == "soak":
                r = soak(
                    Path(tmp),
                    n=10,
                    rate_hz=20,
                    seconds=soak_s,
                    fault_every_s=60.0 if soak_s > 300 else 25.0,
                    log=_log,
                )
                results["soak"] = {**r, "trials": [vars(t) for t in r["trials"]]}
            results.setdefault("seconds", {})[section] = round(time.monotonic() - t0, 1)
            results.setdefault("load", {})[section] = [
                round(load0, 2),
                round(os.getloadavg()[0], 2),
            ]
            json_path.write_text(
                json.dumps(results, indent=1, default=str) + "\n", encoding="utf-8"
            )
            write_doc(results, args.out)
    if args.json:
        print(json.dumps(results, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
