"""Coordinator against consensus (issue 17), side by side; writes docs/CONSENSUS.json and
docs/CONSENSUS.md (every figure on the page comes from this script's run).

    .venv/bin/python benchmarks/consensus.py [--seeds 2] [--quick] [--no-bus]

* the bundled scenarios, in-process: the coordinator's Euler run (what lockstep ``up``
  equals bit for bit) against ``simulate_consensus`` (what lockstep ``up`` in consensus
  mode equals bit for bit) at the default rounds per tick, and the least rounds that
  keep the final scale within 1 % and J within 5 %;
* random minimally rigid (Henneberg) formations, n = 4..50: the same, with the diameters
  of G and G_tri, and the least rounds for which every agent's s* stays within 1 % of the
  true s* after the first second;
* messages and bytes per tick per agent, from real encoded messages (``protocols.codec``),
  and counted in recordings of real lockstep runs (``up --record``, both modes);
* realtime: State -> Command latency of each agent's tick (p50/p99) and missed ticks,
  both modes, recorded runs of the same scenario on the same machine in the same run.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from collections import Counter, deque
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
from shapeform.formation import FormationLaw, LawSpec, build_graph, henneberg_graph  # noqa: E402
from shapeform.formation.consensus import (  # noqa: E402
    N_SUMS,
    ConsensusLaw,
    simulate_law,
)
from shapeform.formation.metrics import shape_error  # noqa: E402
from shapeform.formation.shapes import shape_from_points  # noqa: E402
from shapeform.formation.simulate import simulate_euler, trajectory_from_samples  # noqa: E402
from shapeform.protocols.codec import Stamper, encode  # noqa: E402
from shapeform.protocols.messages import Command, Consensus, Gains, State  # noqa: E402
from shapeform.scenario import ScenarioError, bundled_scenarios, load_scenario  # noqa: E402
from shapeform.scenario.law import consensus_law, law_for  # noqa: E402
from shapeform.scenario.model import ControlConfig  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
ROUNDS = (1, 2, 3, 4, 6, 8, 12)
SCALE_TOL, J_TOL, TRACK_TOL = 0.01, 0.05, 0.01
#: Extra rounds at tick 0 (``[control] consensus_warmup_rounds``' default).
WARMUP = ControlConfig.consensus_warmup_rounds


def _rel(a: float, b: float) -> float:
    return abs(a - b) / abs(b) if b else abs(a - b)


def _diameter(adj: list[list[int]]) -> int:
    best = 0
    for s in range(len(adj)):
        dist = {s: 0}
        queue = deque([s])
        while queue:
            u = queue.popleft()
            for v in adj[u]:
                if v not in dist:
                    dist[v] = dist[u] + 1
                    queue.append(v)
        best = max(best, max(dist.values()))
    return best


def _compare(law: FormationLaw, z0: np.ndarray, dt: float, ticks: int, cl: ConsensusLaw) -> dict:
    """The coordinator's Euler run against the consensus run at each rounds-per-tick count:
    final scale and J (both measured by trajectory_from_samples on the law)."""
    graph = law.graph
    ref = simulate_euler(law, z0, duration=ticks * dt, dt=dt)
    ref_scale = float(ref.scale[-1])
    ref_err = shape_error(ref.z[-1], graph.edges, law.sbar)[0]
    first = max(1, int(round(1.0 / dt)))
    out: dict[str, Any] = {
        "coordinator": {"final_scale": ref_scale, "cost_J": ref.cost_j, "shape_error": ref_err},
        "rounds": {},
    }
    least_final = least_track = None
    wanted = sorted({cl.rounds, *ROUNDS})
    for r in wanted:
        run = simulate_law(graph, _with_rounds(cl, r), z0, dt=dt, ticks=ticks)
        traj = trajectory_from_samples(law, run.t, run.z, integrator="consensus")
        scale, cost = float(traj.scale[-1]), traj.cost_j
        err = np.abs(run.scale_error)
        row = {
            "final_scale": scale,
            "cost_J": cost,
            "shape_error": shape_error(run.z[-1], graph.edges, law.sbar)[0],
            "scale_diff": _rel(scale, ref_scale),
            "J_diff": _rel(cost, ref.cost_j),
            "consensus_error_max": float(err.max()),
            "consensus_error_after_1s": float(err[first:].max()) if len(err) > first else None,
        }
        row["ok"] = row["scale_diff"] <= SCALE_TOL and row["J_diff"] <= J_TOL
        out["rounds"][r] = row
        if least_final is None and row["ok"]:
            least_final = r
        track = row["consensus_error_after_1s"]
        if least_track is None and track is not None and track <= TRACK_TOL:
            least_track = r
        if least_final is not None and least_track is not None and r >= cl.rounds:
            break
    out["least_rounds_final"] = least_final
    out["least_rounds_track"] = least_track
    return out


def _with_rounds(cl: ConsensusLaw, rounds: int) -> ConsensusLaw:
    return ConsensusLaw(
        sbar=cl.sbar,
        gain=cl.gain,
        normalize=cl.normalize,
        max_speed=cl.max_speed,
        rounds=rounds,
        axis_gains=cl.axis_gains,
        constant_scale=cl.constant_scale,
        warmup=cl.warmup,
    )


def _graph_figures(graph: Any) -> dict[str, Any]:
    g_adj: list[list[int]] = [[] for _ in range(graph.n)]
    for a, b in graph.edges:
        g_adj[int(a)].append(int(b))
        g_adj[int(b)].append(int(a))
    tri = [graph.tri_neighbours(i) for i in range(graph.n)]
    return {
        "n": graph.n,
        "diameter_G": _diameter(g_adj),
        "diameter_G_tri": _diameter(tri),
        "deg_tri_mean": float(np.mean([len(t) for t in tri])),
        "deg_tri_max": max(len(t) for t in tri),
    }


def bundled(quick: bool) -> list[dict[str, Any]]:
    rows = []
    for name in sorted(bundled_scenarios()):
        row: dict[str, Any] = {"scenario": name}
        try:
            sc = load_scenario(name, overrides={"coordination": "consensus"})
        except ScenarioError as exc:
            row["refused"] = str(exc)
            rows.append(row)
            continue
        ticks = min(sc.ticks, 200) if quick else sc.ticks
        law = law_for(sc)
        row.update(_graph_figures(sc.graph))
        row.update(ticks=ticks, dt=sc.control.dt, default_rounds=sc.control.consensus_rounds)
        row.update(_compare(law, sc.initial, sc.control.dt, ticks, consensus_law(sc, law)))
        rows.append(row)
        print(f"  {name}: least rounds {row['least_rounds_final']}", flush=True)
    return rows


def random_formation(n: int, seed: int) -> tuple[Any, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(1000 * n + seed)
    graph = build_graph(n, henneberg_graph(n, rng))
    points = rng.uniform(-1.0, 1.0, size=(n, 2)) * np.sqrt(n)
    z0 = 1.3 * points + rng.normal(scale=0.3, size=(n, 2))
    return graph, shape_from_points(points, graph.edges), z0


def randoms(sizes: list[int], seeds: int, quick: bool, warmup: int) -> list[dict[str, Any]]:
    dt, ticks = 0.05, (100 if quick else 400)  # 20 Hz, 20 s
    rows = []
    for n in sizes:
        for seed in range(seeds):
            graph, sbar, z0 = random_formation(n, seed)
            spec = LawSpec(normalize="size-free", gain=1.0, max_speed=1e6)
            law = FormationLaw(graph, sbar, spec, z0=z0)
            cl = ConsensusLaw(sbar=law.sbar, gain=1.0, normalize="size-free", max_speed=1e6,
                              rounds=3, warmup=warmup)  # fmt: skip
            row = {"seed": seed, "ticks": ticks, "dt": dt, **_graph_figures(graph)}
            t0 = time.monotonic()
            row.update(_compare(law, z0, dt, ticks, cl))
            row["seconds"] = time.monotonic() - t0
            rows.append(row)
            print(f"  n={n} seed={seed}: least rounds {row['least_rounds_final']} / "
                  f"{row['least_rounds_track']} ({row['seconds']:.0f} s)", flush=True)  # fmt: skip
    return rows


def _sample_messages(graph: Any, rounds: int) -> dict[str, int]:
    """Encoded sizes (bytes) of one tick's messages with realistic values."""
    n = graph.n
    agent = Stamper("agent-12", "0123456789abcdef", boot=123456789012345)
    coord = Stamper("coordinator", "0123456789abcdef", boot=123456789012345)
    rng = np.random.default_rng(0)

    def f() -> float:
        return float(rng.normal() * 3.7)

    k = 1234
    state = agent.make(State, key="s", tick=k, agent=12, x=f(), y=f(), vx=f(), vy=f(), hold=False)
    cmd = agent.make(Command, key="c", tick=k, agent=12, vx=f(), vy=f(), saturated=False,
                     hold=False, gains_tick=k)  # fmt: skip
    deg = max(len(graph.tri_neighbours(i)) for i in range(n))
    cons = agent.make(Consensus, key="x", tick=k, agent=12, round=rounds,
                      x=[f() for _ in range(N_SUMS)],
                      flows=[f() for _ in range(N_SUMS * deg)])  # fmt: skip
    gains = coord.make(Gains, key="g", tick=k, mode="varying", scale=f(),
                       weights=[f() for _ in range(graph.n_tri)], axis_gains=[1.0] * (2 * n),
                       hold=False, missing=[], normalize="unit", mismatch=abs(f()))  # fmt: skip
    return {
        "State": len(encode(state)),
        "Command": len(encode(cmd)),
        "Consensus (largest deg_tri)": len(encode(cons)),
        "Gains": len(encode(gains)),
    }


def traffic(graph: Any, rounds: int) -> dict[str, Any]:
    """Messages and bytes per tick, per agent (mean over agents), in both modes."""
    sizes = _sample_messages(graph, rounds)
    degs = [len(graph.tri_neighbours(i)) for i in range(graph.n)]
    deg = float(np.mean(degs))
    cons_bytes = sizes["Consensus (largest deg_tri)"]  # an upper bound per message
    s, c, g = sizes["State"], sizes["Command"], sizes["Gains"]
    return {
        "sizes": sizes,
        "coordinator": {
            "agent_sent_msgs": 2,
            "agent_sent_bytes": s + c,
            "agent_received_msgs": deg + 1,
            "agent_received_bytes": deg * s + g,
            "coordinator_received_msgs": graph.n,
            "coordinator_received_bytes": graph.n * s,
            "coordinator_sent_bytes": g,
        },
        "consensus": {
            "agent_sent_msgs": 2 + rounds + 1,
            "agent_sent_bytes": s + c + (rounds + 1) * cons_bytes,
            "agent_received_msgs": deg * (rounds + 2),
            "agent_received_bytes": deg * (s + (rounds + 1) * cons_bytes),
        },
    }


def _up(
    scenario: str, mode: str, coordination: str, duration: float, out: Path, rate: float
) -> dict:
    cmd = [sys.executable, "-m", "shapeform", "up", scenario, "--mode", mode, "--duration",
           str(duration), "--rate-hz", str(rate), "--coordination", coordination, "--json",
           "--run-dir", str(out.with_suffix("")), "--record", str(out)]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=ROOT)
    if proc.returncode != 0:
        raise RuntimeError(
            f"up {coordination} {mode} exited {proc.returncode}: {proc.stderr[-2000:]}"
        )
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _recorded(path: Path, n: int, ticks: int) -> dict[str, Any]:
    from shapeform.recording import read_run

    run = read_run(path)
    count: Counter[str] = Counter()
    size: Counter[str] = Counter()
    state_ns: dict[tuple[int, int], int] = {}
    cmd_ns: dict[tuple[int, int], int] = {}
    for m in run.iter_messages():
        d = m.decoded
        if not isinstance(d, dict) or not m.topic.startswith("shapeform/"):
            continue  # the derived Foxglove channels
        kind = m.topic.rsplit("/", 1)[-1]
        if kind in ("state", "cmd", "consensus", "gains"):
            count[kind] += 1
            size[kind] += len(m.data)
        tick, agent = d.get("tick"), d.get("agent")
        if kind == "state" and (agent, tick) not in state_ns:
            state_ns[(agent, tick)] = int(d["t_ns"])
        if kind == "cmd" and not d.get("hold") and (agent, tick) not in cmd_ns:
            cmd_ns[(agent, tick)] = int(d["t_ns"])
    lat = [(cmd_ns[k] - state_ns[k]) / 1e6 for k in cmd_ns if k in state_ns]
    agent_kinds = ("state", "cmd", "consensus")
    return {
        "per_agent_per_tick_msgs": {k: count[k] / (n * ticks) for k in agent_kinds},
        "per_agent_per_tick_bytes": {k: size[k] / (n * ticks) for k in agent_kinds},
        "gains_per_tick": count["gains"] / ticks,
        "commands": len(cmd_ns),
        "latency_ms_p50": float(np.percentile(lat, 50)) if lat else None,
        "latency_ms_p99": float(np.percentile(lat, 99)) if lat else None,
    }


def bus_runs(quick: bool) -> dict[str, Any]:
    """Real runs of hexagon-6 under up --record, both modes: lockstep (messages counted,
    re-publications included) and realtime (latency, missed ticks), consensus with the
    default 3 rounds per tick and with 1."""
    out: dict[str, Any] = {"scenario": "hexagon-6"}
    sc = load_scenario("hexagon-6")
    realtime = 5.0 if quick else 10.0
    with tempfile.TemporaryDirectory() as tmp:
        one = Path(tmp) / "hexagon-6.toml"  # the same scenario, 1 round per tick
        one.write_text(sc.text.replace("[control]\n", "[control]\nconsensus_rounds = 1\n", 1))
        hz = sc.control.rate_hz
        plan = [
            ("lockstep", 2.0, "coordinator", "hexagon-6", "", hz),
            ("lockstep", 2.0, "consensus", "hexagon-6", "", hz),
            ("realtime", realtime, "coordinator", "hexagon-6", "", hz),
            ("realtime", realtime, "consensus", "hexagon-6", "", hz),
            ("realtime", realtime, "consensus", str(one), "R=1", hz),
            ("realtime", realtime, "coordinator", "hexagon-6", "20 Hz", 20.0),
            ("realtime", realtime, "consensus", "hexagon-6", "20 Hz", 20.0),
        ]
        for mode, duration, coord, scenario, tag, rate in plan:
            path = Path(tmp) / f"{coord}-{mode}{tag.replace(' ', '')}.mcap"
            load0 = os.getloadavg()[0]
            up = _up(scenario, mode, coord, duration, path, rate)
            ticks = int(round(duration * rate))
            rec = _recorded(path, sc.n, ticks)
            rec.update(
                load_before=round(load0, 2),
                load_after=round(os.getloadavg()[0], 2),
                ticks=ticks,
                holds=up["observed"]["holds"],
                carried_forward=up["observed"]["carried_forward"],
                missed_commands=sc.n * ticks - rec["commands"],
                shape_error=up["shape_error"],
                final_scale=up["final_scale"],
                rate_hz=rate,
            )
            out[f"{coord}-{mode}" + (f"-{tag}" if tag else "")] = rec
            print(f"  {coord} {mode} {tag}: {rec['per_agent_per_tick_msgs']}", flush=True)
    return out


def _bus_only(out: Path) -> int:
    """The up runs again (same day, other load); the rest of the JSON is kept, with both
    dates and loads on the page."""
    from benchmarks.consensus_page import page  # noqa: PLC0415

    result = json.loads((out / "CONSENSUS.json").read_text())
    t0 = time.monotonic()
    result["bus_date"] = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    result["bus_load_before"] = [round(x, 2) for x in os.getloadavg()]
    result["bus"] = bus_runs(False)
    result["bus_load_after"] = [round(x, 2) for x in os.getloadavg()]
    result["bus_seconds"] = time.monotonic() - t0
    (out / "CONSENSUS.json").write_text(json.dumps(result, indent=1) + "\n")
    (out / "CONSENSUS.md").write_text(page(result))
    print(f"wrote {out / 'CONSENSUS.md'} (bus runs again, {result['bus_seconds']:.0f} s)")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--quick", action="store_true", help="short runs, few sizes (a smoke test)")
    parser.add_argument("--no-bus", dest="bus", action="store_false", help="skip the up runs")
    parser.add_argument("--out", type=Path, default=DOCS, help="directory of the page and JSON")
    parser.add_argument(
        "--bus-only", dest="bus_only", action="store_true",
        help="run only the up runs again; the in-process figures from the existing JSON",
    )  # fmt: skip
    args = parser.parse_args(argv)
    if args.bus_only:
        return _bus_only(args.out)
    sizes = [4, 6, 10] if args.quick else [4, 5, 6, 8, 10, 15, 20, 30, 40, 50]
    t0 = time.monotonic()
    result: dict[str, Any] = {
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "cpus": os.cpu_count(),
        "load_before": [round(x, 2) for x in os.getloadavg()],
        "quick": args.quick,
    }
    print("bundled scenarios", flush=True)
    result["bundled"] = bundled(args.quick)
    print("random formations", flush=True)
    result["random"] = randoms(sizes, args.seeds, args.quick, WARMUP)
    if not args.quick:  # the same without the warm-up rounds at tick 0
        print("random formations, no warm-up", flush=True)
        result["random_no_warmup"] = randoms(sizes, 1, args.quick, 0)
    result["warmup"] = WARMUP
    result["traffic"] = {}
    for n in (4, 6, 10, 20, 50):
        graph, _, _ = random_formation(n, 0)
        result["traffic"][n] = traffic(graph, 3)
    if args.bus:
        print("bus runs", flush=True)
        result["bus"] = bus_runs(args.quick)
    result["load_after"] = [round(x, 2) for x in os.getloadavg()]
    result["seconds"] = time.monotonic() - t0
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "CONSENSUS.json").write_text(json.dumps(result, indent=1) + "\n")
    from benchmarks.consensus_page import page  # noqa: PLC0415

    (args.out / "CONSENSUS.md").write_text(page(result))
    print(f"wrote {args.out / 'CONSENSUS.md'} and CONSENSUS.json ({result['seconds']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
