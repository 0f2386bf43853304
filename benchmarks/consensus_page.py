"""docs/CONSENSUS.md from the JSON of ``benchmarks/consensus.py`` (every figure from the run)."""

from __future__ import annotations

from typing import Any

__all__ = ["page"]


def _f(x: Any, fmt: str = ".4g") -> str:
    return "-" if x is None else format(x, fmt)


def _pct(x: Any) -> str:
    return "-" if x is None else f"{100 * x:.3g}%"


def _bundled(rows: list[dict[str, Any]]) -> list[str]:
    out = [
        "| scenario | n | diam G / G_tri | ticks | final scale coord. | consensus (R=3) | "
        "diff | J coord. | J consensus | diff | max s* error | least R (1% / 5%) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    refused = []
    for r in rows:
        if "refused" in r:
            why = r["refused"].split(".toml: ", 1)[-1]  # without the machine's path
            refused.append(f"* `{r['scenario']}`: refused, {why}")
            continue
        c = r["coordinator"]
        d = (
            r["rounds"][str(r["default_rounds"])]
            if str(r["default_rounds"]) in r["rounds"]
            else r["rounds"][r["default_rounds"]]
        )
        out.append(
            f"| {r['scenario']} | {r['n']} | {r['diameter_G']} / {r['diameter_G_tri']} | "
            f"{r['ticks']} | {c['final_scale']:.6g} | {d['final_scale']:.6g} | "
            f"{_pct(d['scale_diff'])} | {c['cost_J']:.6g} | {d['cost_J']:.6g} | "
            f"{_pct(d['J_diff'])} | {d['consensus_error_max']:.2e} | "
            f"{_f(r['least_rounds_final'], 'd')} |"
        )
    return out + [""] + refused


def _row(r: dict[str, Any], rounds: int) -> dict[str, Any]:
    rs = r["rounds"]
    return rs.get(str(rounds)) or rs.get(rounds)  # type: ignore[return-value]


def _random(rows: list[dict[str, Any]]) -> list[str]:
    out = [
        "| n | seed | diam G / G_tri | deg_tri mean / max | scale diff (R=3) | J diff (R=3) | "
        "max s* error after 1 s (R=3) | least R: final 1% + J 5% | least R: s* within 1% "
        "after 1 s |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        d = _row(r, 3)
        out.append(
            f"| {r['n']} | {r['seed']} | {r['diameter_G']} / {r['diameter_G_tri']} | "
            f"{r['deg_tri_mean']:.1f} / {r['deg_tri_max']} | {_pct(d['scale_diff'])} | "
            f"{_pct(d['J_diff'])} | {_f(d['consensus_error_after_1s'], '.2e')} | "
            f"{_f(r['least_rounds_final'], 'd')} | {_f(r['least_rounds_track'], 'd')} |"
        )
    return out


def _summary(rows: list[dict[str, Any]]) -> list[str]:
    ok3 = sum(1 for r in rows if _row(r, 3)["ok"])
    worst_s = max(_row(r, 3)["scale_diff"] for r in rows)
    worst_j = max(_row(r, 3)["J_diff"] for r in rows)
    by_diam: dict[int, list[int]] = {}
    for r in rows:
        if r["least_rounds_track"] is not None:
            by_diam.setdefault(r["diameter_G_tri"], []).append(r["least_rounds_track"])
    diam = ", ".join(
        f"diameter {d}: {min(v)}-{max(v)}" if min(v) != max(v) else f"diameter {d}: {v[0]}"
        for d, v in sorted(by_diam.items())
    )
    never = sum(1 for r in rows if r["least_rounds_track"] is None)
    return [
        f"* With the default 3 rounds per tick, {ok3} of {len(rows)} random formations end "
        f"within 1% of the coordinator's final scale and 5% of its J (worst: scale "
        f"{_pct(worst_s)}, J {_pct(worst_j)}).",
        f"* Rounds per tick for every agent's s* within 1% after the first second, by the "
        f"diameter of G_tri: {diam or '-'}"
        + (f"; {never} formation(s) needed more than the largest count tried" if never else "")
        + ".",
    ]


def _no_warmup(rows: list[dict[str, Any]], warm: list[dict[str, Any]]) -> list[str]:
    """The same formations (seed 0) without the warm-up rounds at tick 0."""
    with_w = {(r["n"], r["seed"]): r for r in warm}
    out = [
        "| n | J diff (R=3), no warm-up | J diff (R=3), warm-up | scale diff (R=3), no warm-up "
        "| scale diff (R=3), warm-up | least R (1% / 5%), no warm-up | warm-up |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        w = with_w.get((r["n"], r["seed"]))
        d, dw = _row(r, 3), (_row(w, 3) if w else None)
        out.append(
            f"| {r['n']} | {_pct(d['J_diff'])} | {_pct(dw and dw['J_diff'])} | "
            f"{_pct(d['scale_diff'])} | {_pct(dw and dw['scale_diff'])} | "
            f"{_f(r['least_rounds_final'], 'd')} | {_f(w and w['least_rounds_final'], 'd')} |"
        )
    return out


def _traffic(t: dict[str, Any]) -> list[str]:
    out = [
        "| n | State B | Command B | Consensus B (largest deg_tri) | Gains B | coordinator mode: "
        "agent sends msgs / B | receives msgs / B | coordinator receives msgs / B | consensus "
        "(R=3): agent sends msgs / B | receives msgs / B |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for n, row in sorted(t.items(), key=lambda kv: int(kv[0])):
        s, c, k = row["sizes"], row["coordinator"], row["consensus"]
        out.append(
            f"| {n} | {s['State']} | {s['Command']} | {s['Consensus (largest deg_tri)']} | "
            f"{s['Gains']} | {c['agent_sent_msgs']} / {c['agent_sent_bytes']} | "
            f"{c['agent_received_msgs']:.1f} / {c['agent_received_bytes']:.0f} | "
            f"{c['coordinator_received_msgs']} / {c['coordinator_received_bytes']} | "
            f"{k['agent_sent_msgs']} / {k['agent_sent_bytes']} | "
            f"{k['agent_received_msgs']:.1f} / {k['agent_received_bytes']:.0f} |"
        )
    return out


def _bus_reading(b: dict[str, Any]) -> list[str]:
    """What the table says, in numbers from it."""
    rows = {k: r for k, r in b.items() if isinstance(r, dict)}
    out = []
    lc, lx = rows.get("coordinator-lockstep"), rows.get("consensus-lockstep")
    if lc and lx:
        out.append(
            f"* Lockstep: a tick takes State -> Command {_f(lc['latency_ms_p50'], '.1f')} ms "
            f"(p50) through the coordinator against {_f(lx['latency_ms_p50'], '.1f')} ms "
            "through the R + 1 = 4 rounds with the neighbours; both runs end in the same "
            "positions (each equals its in-process run bit for bit)."
        )
    for key, r in rows.items():
        if key.endswith("lockstep"):
            continue
        n_cmd = r["ticks"] * 6
        out.append(
            f"* Realtime `{key}` at {r.get('rate_hz', 50):g} Hz: {r['missed_commands']} of "
            f"{n_cmd} commands missing or held ({100 * r['missed_commands'] / n_cmd:.0f}%), "
            f"shape error {r['shape_error']:.1e} at the end (load {r['load_before']} -> "
            f"{r['load_after']})."
        )
    out.append(
        "* Why consensus suffers in realtime here: each agent receives deg_tri (R + 2) "
        "messages per tick instead of deg_tri + 1 (25 against 6 on hexagon-6 at R = 3), and "
        "the rounds are R + 1 message waves inside one tick; on this shared 2-core machine "
        "the Python receive path falls behind (the recorded States arrived hundreds of ms "
        "after they were sent in a run of 21:47 UTC), neighbours' States go stale_ticks old "
        "and the agents HOLD. The estimates stay consistent through it (the edge-flow form), "
        "but the formation moves less. Fewer rounds, a lower rate or an idle machine are "
        "the levers; which n a 20 Hz consensus team reaches without missed ticks was not "
        "measured."
    )
    return out


def _bus(b: dict[str, Any]) -> list[str]:
    out = [
        f"`{b['scenario']}` under `shapeform up --record` (6 agents; 50 Hz unless said), both "
        "modes, one after the other:",
        "",
        "| mode | coordination | ticks | msgs per agent per tick (State / Command / "
        "Consensus) | bytes per agent per tick (same) | Gains per tick | State -> Command "
        "p50 / p99, ms | commands missing | HOLDs | shape error | load before / after |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for key, r in b.items():
        if not isinstance(r, dict):
            continue
        coord, mode, *tag = key.split("-")
        coord += f" ({tag[0]})" if tag else (" (R=3)" if coord == "consensus" else "")
        m, by = r["per_agent_per_tick_msgs"], r["per_agent_per_tick_bytes"]
        out.append(
            f"| {mode} | {coord} | {r['ticks']} | {m['state']:.2f} / {m['cmd']:.2f} / "
            f"{m['consensus']:.2f} | {by['state']:.0f} / {by['cmd']:.0f} / {by['consensus']:.0f} | "
            f"{r['gains_per_tick']:.2f} | {_f(r['latency_ms_p50'], '.2f')} / "
            f"{_f(r['latency_ms_p99'], '.2f')} | {r['missed_commands']} | {r['holds']} | "
            f"{r['shape_error']:.2e} | {r['load_before']} / {r['load_after']} |"
        )
    return out


def page(res: dict[str, Any]) -> str:
    lines = [
        "# Coordinator-free formations (issue 17): coordinator against consensus",
        "",
        "Generated by `.venv/bin/python benchmarks/consensus.py` (raw figures in "
        "`docs/CONSENSUS.json`); do not edit, regenerate.",
        f"Run of {res['date']} on {res['cpus']} CPUs, 1/5/15-minute load average "
        f"{' / '.join(map(str, res['load_before']))} before and "
        f"{' / '.join(map(str, res['load_after']))} after (the machine is shared), "
        f"{res['seconds'] / 60:.1f} min wall" + (" (--quick)" if res.get("quick") else "") + ".",
        "",
        "**The algorithm.** The paper's time-varying scale needs four global sums "
        "(`s_N`, `s_D`, `Sbar.r`, `|r|^2`), each a sum of terms every agent computes from its "
        "own and its G neighbours' positions; given them, each agent's velocity needs only its "
        "1- and 2-hop neighbours (`formation.consensus`). In consensus mode no coordinator "
        "runs: each agent tracks the mean of the terms by dynamic average consensus over "
        "G_tri (Metropolis weights) in edge-flow form (`formation.consensus_flows`), R rounds "
        "per control tick, one Consensus message per round; `n x_i` is its estimate of the "
        "sums. The coordinator's run is the Euler run of `formation.simulate` (what lockstep "
        "`up` equals bit for bit); the consensus run is `simulate_consensus` (what lockstep "
        "`up --coordination consensus` equals bit for bit, tests/app/test_consensus_up.py).",
        "",
        "## Bundled scenarios",
        "",
        "In-process, each scenario's own duration and rate; `least R`: the fewest rounds per "
        f"tick (of {', '.join(str(x) for x in (1, 2, 3, 4, 6, 8, 12))}) that end within 1% of "
        "the coordinator's final scale and 5% of its J.",
        "",
        *_bundled(res["bundled"]),
        "",
        "## Random minimally rigid formations, n = 4..50",
        "",
        "Henneberg graphs, desired points uniform in a square of side 2 sqrt(n) m, start 1.3x "
        "the points plus 0.3 m noise; size-free gain 1/s, 20 Hz, 20 s (400 ticks), "
        f"{res.get('warmup', 0)} warm-up rounds at tick 0. The errors in s* are each agent's "
        "relative error against s* of the true positions.",
        "",
        *_summary(res["random"]),
        "",
        *_random(res["random"]),
        "",
    ]
    if "random_no_warmup" in res:
        lines += [
            f"**The warm-up.** At tick 0 every estimate starts from the agent's own terms; "
            f"with `[control] consensus_warmup_rounds` (default {res.get('warmup')}) the agents "
            "run that many more rounds at tick 0 before anyone moves. Without them the first "
            "ticks' velocities come from poor estimates, which costs J:",
            "",
            *_no_warmup(res["random_no_warmup"], res["random"]),
            "",
        ]
    lines += [
        "## Messages and bytes per tick per agent",
        "",
        "From real encoded messages (`protocols.codec.encode`, JSON; Zenoh's own framing not "
        "counted) of random formations; per agent and tick, means over agents. Coordinator "
        "mode: an agent sends State and Command and receives its deg_tri neighbours' States "
        "and the Gains (which grow with |E_tri|: one weight per G_tri edge, two axis gains per "
        "agent); the coordinator receives all n States. Consensus mode (R = 3): an agent sends "
        "State, R + 1 Consensus and Command and receives deg_tri States and deg_tri (R + 1) "
        "Consensus (4 sums and 4 flows per neighbour each; the largest neighbourhood's size is "
        "used for every message, an upper bound).",
        "",
        *_traffic(res["traffic"]),
        "",
    ]
    if "bus" in res:
        lines += [
            "## On the bus: recorded runs",
            "",
            *_bus(res["bus"]),
            "",
            "Counts include the lockstep re-publications (a wait longer than 0.15 s sends the "
            "tick's messages again). State -> Command: the agent's own Command(k) time stamp "
            "minus its State(k) time stamp (one clock) over the commands that did not hold: in "
            "coordinator mode the way through the coordinator and back, in consensus mode the "
            "R + 1 rounds with the neighbours. Commands missing: ticks without a moving Command "
            "(skipped by a late agent, or HOLD).",
            "",
            *_bus_reading(res["bus"]),
            "",
        ]
        if "bus_date" in res:
            lines[-1:-1] = [
                "",
                f"(These runs: {res['bus_date']}, "
                f"load {' / '.join(map(str, res['bus_load_before']))} "
                f"before and {' / '.join(map(str, res['bus_load_after']))} after.)",
            ]
    lines += [
        "## Restart and loss (tested, not benchmarked)",
        "",
        "* **Restart.** Every agent answers a snapshot queryable `agent/<i>/snapshot` with "
        "its last three ticks of States and Consensus rounds and its neighbours' last ones. A "
        "restarted agent resumes at the tick of its newest State its neighbours hold, at that "
        "position. Its estimate is not re-initialised from its own terms (with the "
        "first-order tracker that leaves a lasting error in every agent's sums) but rebuilt: "
        "each edge's two halves, what it had moved to neighbour j (j's copy of its last round "
        "of the previous tick) and what j had moved to it (j's own), so the team's sum of "
        "estimates equals the sum of the local terms again at once. Lockstep stays bit for "
        "bit the in-process run across a SIGKILL and restart "
        "(tests/app/test_consensus_up.py).",
        "* **Loss.** Lockstep: the lost agent's neighbours wait for its State or round and "
        "HOLD after `[bus] stale_s` naming it; their waits hold their own neighbours, so the "
        "whole team stops (as with a lost agent under the coordinator) and resumes when it "
        "comes back. Realtime: the neighbours HOLD (zero velocity, `stale state from agent-j`) "
        "after `stale_ticks`; the consensus goes on without pushing on the lost agent's edges "
        "(its last message is mixed once), so the rest keep estimates of the sums with its "
        "share frozen at its last position; non-neighbours keep flying. Reforming the shape "
        "without it (when the graph minus the agent stays rigid) is not implemented.",
        "* **Refused in consensus mode**, with the reason: `[mission]` (the team's v0 and "
        "leg are the coordinator's guidance) and `[safety]` (the filter needs every pair). "
        "Every scale mode runs; `optimal-constant` and `{ final = x }` take `s_c*` and `Pi` "
        "planned from the scenario's initial geometry by every agent, as the coordinator "
        "plans them (a consensus on the measured start is not done).",
        "",
        "## Not measured",
        "",
        "* The largest n at 20 Hz without a missed tick, for both modes (the realtime figures "
        "above are one 6-agent scenario on a shared, loaded 2-core machine).",
        "",
    ]
    return "\n".join(lines)
