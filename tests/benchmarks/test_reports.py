"""The benchmark reports compute what they print (issue 14): figures that could only be
zero, or judged on one case of several, are now counted or judged on every case."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parents[2] / "benchmarks"


@pytest.fixture(scope="module", autouse=True)
def _benchmarks_on_path():
    sys.path.insert(0, str(BENCHMARKS))
    yield
    sys.path.remove(str(BENCHMARKS))


def _role(crashes: int, uncounted: int, influenced: int) -> dict:
    return {"payloads": 10, "rejects": {"not-json": 10}, "crashes": crashes,
            "uncounted": uncounted, "influenced": influenced, "first_failures": []}  # fmt: skip


def test_the_fuzz_totals_row_adds_the_counts_up(tmp_path):
    """Before: the totals row wrote '0 | 0' as text, whatever the rows said."""
    from reliability_doc import write_doc

    res = {"started": "now", "fuzz": {"agent-1": _role(2, 1, 3), "bridge": _role(0, 0, 1)}}
    write_doc(res, tmp_path / "R.md")
    text = (tmp_path / "R.md").read_text()
    assert "| **total** | **20** | **2** | **1** | **4** | |" in text


def test_earlier_runs_are_rendered_with_their_date_and_commit(tmp_path):
    from reliability_doc import write_doc

    runs = [{"id": "A", "started": "2026-12-13 09:23 UTC", "commit": "addd9c9" + "0" * 33,
             "what": "a first run", "figures": {"hold_ms_p50": 63}}]  # fmt: skip
    write_doc({"started": "now", "earlier_runs": runs}, tmp_path / "R.md")
    text = (tmp_path / "R.md").read_text()
    assert "| A | 2026-12-13 09:23 UTC | addd9c9 | a first run | hold_ms_p50 63 |" in text


def test_the_agent_rss_goal_is_judged_at_every_n():
    """Before: only the smallest n counted (55.8 MB, met) while n = 30 measured 76.3 MB."""
    import perf_report
    import run

    details = {
        "realtime20": {"runs": [{"agents": 10, "agent_rss_mb": 55.8, "load1": 1.0},
                                {"agents": 30, "agent_rss_mb": 76.3, "load1": 2.0}],
                       "max_agents": 0},
        "bare_rss": {"mb": 24.6},
    }  # fmt: skip
    figures = run._figures(details)
    assert (figures["agent_rss_mb"], figures["agent_rss_n"]) == (76.3, 30)
    row = perf_report.verdicts({**figures, "details": details})["rss"]
    assert row["met"] is False and "n = 30" in row["figure"]


def test_the_recorder_baseline_is_its_own_run(tmp_path):
    """Before: the raw counter ran alongside the recorder, so raw = sent / producer time and
    recorder / raw = 1 by construction; now its rate is the baseline run's own."""
    import importlib.util

    from shapeform.protocols import codec, keys, messages

    spec = importlib.util.spec_from_file_location("recorder_bench", BENCHMARKS / "recorder.py")
    bench = importlib.util.module_from_spec(spec)
    sys.modules["recorder_bench"] = bench  # dataclasses look their module up there
    spec.loader.exec_module(bench)
    from recorder_zenoh import ZenohReport

    stamp = codec.Stamper("agent-1", bench.SCENARIO_HASH)
    key = keys.state_key(bench.FLEET, 1)

    class Source:  # a recorder run of 100 messages in 1 s; its baseline run took 0.5 s
        name = "fake"

        def run(self, *, rate_hz, seconds, agents, deliver):
            for k in range(100):
                msg = stamp.make(messages.State, key=key, tick=k, agent=1, x=0.0, y=0.0,
                                 vx=0.0, vy=0.0, hold=False)  # fmt: skip
                deliver(key, codec.encode(msg), 10**18 + k)
            return ZenohReport(100, 100, 1.0, baseline=100, baseline_sent=100, baseline_s=0.5)

    result = bench.measure(Source(), 100, seconds=1.0, agents=1, workdir=tmp_path)
    assert result.zero_loss and result.achieved_rate == 100.0
    assert result.baseline_rate == 200.0  # the baseline run's, not sent / producer_s (100)


def test_the_floor_goal_is_judged_at_every_n_and_one_late_tick_is_not_zero_agents():
    """Issue 20: agent CPU per tick against its floor at each n (1.5x), and the 20 Hz
    capacity also with at most 1% missed ticks."""
    import perf_report
    import run

    def floor(n, agent, base):
        return {"agents": n, "g_tri_edges": 3 * n, "neighbours_of_agent_1": 5, "ticks": 300,
                "cpu_ms_per_tick": {"agent": agent, "agent_floor": base, "coordinator": 2.0,
                                    "coordinator_floor": 1.0},
                "cpu_ms_per_tick_agents_median": agent, "agent_over_floor": agent / base,
                "coordinator_over_floor": 2.0, "load1": [0.5, 0.7]}  # fmt: skip

    def rt(n, missed):
        return {"agents": n, "ticks": 400, "missed_ticks": missed, "all_started": True,
                "load1": 1.0}  # fmt: skip

    details = {
        "floor": {"10": floor(10, 1.4, 1.0), "50": floor(50, 1.6, 1.0)},
        "realtime20": {"runs": [rt(10, 0), rt(20, 4), rt(30, 5)], "max_agents": 10},
    }
    figures = run._figures(details)
    assert figures["realtime_max_agents_20hz_1pct"] == 20  # 4 of 400 is 1%, 5 is more
    rows = perf_report.verdicts({**figures, "details": details})
    assert rows["floor_10"]["met"] is True and rows["floor_50"]["met"] is False
    assert rows["floor_50"]["ratio"] == pytest.approx(1.6)
    assert rows["realtime20"]["measured"] == 10 and rows["realtime20_1pct"]["measured"] == 20
    text = perf_report.markdown(
        {**figures, "details": {"floor": details["floor"]}, "goals": rows, "errors": {},
         "meta": {"quick": True, "started": "now", "cpus": 2, "python": "3.11",
                  "seconds": 1.0, "load1_end": 0.5}},
        analysis="-",
    )  # fmt: skip
    assert "| 50 | 150 | 5 | 300 | 1.6 | 1 | 1.6 |" in text


def test_consensus_capacity_is_reported_beside_the_coordinators():
    """Issue 17: the largest n at 20 Hz for both modes, same run, in one table."""
    import perf_report
    import run

    def rt(n, missed, coordination):
        return {"agents": n, "ticks": 155, "missed_ticks": missed, "command_missed_ticks": missed,
                "skipped_states": 0, "late_gains": 0, "all_started": True, "load1": 1.0,
                "coordination": coordination, "cpu_ms_per_agent_tick": 2.0,
                "cpu_ms_coordinator_tick": 0.0, "agent_rss_mb": 60.0,
                "cores": {"agents": 1.0, "coordinator": 0.0, "router": 0.1}}  # fmt: skip

    details = {
        "realtime20": {"runs": [rt(10, 0, "coordinator"), rt(20, 9, "coordinator")],
                       "max_agents": 10},
        "realtime20_consensus": {"runs": [rt(6, 0, "consensus"), rt(10, 3, "consensus")],
                                 "max_agents": 6},
    }  # fmt: skip
    figures = run._figures(details)
    row = perf_report.verdicts({**figures, "details": details})["realtime20_consensus"]
    assert (row["measured"], row["baseline"]) == (6, 10)
    lines = perf_report._md_scaling({"details": details})
    assert "| consensus | 10 | 1 | 155 | 3 | 3 | 0 | 0 | 1 | 0 | 0.1 | 2 | 0 | 60 | 1.0 |" in lines


def test_the_grouped_layout_is_judged_against_one_process_per_agent():
    """Issue 20: several agents per process, the 20 Hz capacity beside the default layout."""
    import perf_report
    import run

    def rt(n, missed, k):
        return {"agents": n, "agents_per_process": k, "ticks": 155, "missed_ticks": missed,
                "command_missed_ticks": missed, "skipped_states": 0, "late_gains": missed,
                "all_started": True, "load1": 1.0, "cpu_ms_per_agent_tick": 1.3,
                "cpu_ms_coordinator_tick": 2.0, "agent_rss_mb": 59.0,
                "cores": {"agents": 0.5, "coordinator": 0.1, "router": 0.1}}  # fmt: skip

    details = {
        "realtime20": {"runs": [rt(10, 0, 1), rt(20, 9, 1)], "max_agents": 10},
        "realtime20_grouped": {"runs": [rt(20, 0, 5), rt(50, 40, 5)], "max_agents": 20},
    }
    figures = run._figures(details)
    row = perf_report.verdicts({**figures, "details": details})["realtime20_grouped"]
    assert (row["measured"], row["baseline"], row["met"]) == (20, 10, False)
    assert "5 agents per process" in row["figure"]
    lines = perf_report._md_scaling({"details": details})
    assert (
        "| coordinator | 50 | 5 | 155 | 40 | 40 | 0 | 40 | 0.5 | 0.1 | 0.1 | 1.3 | 2 | 59 | 1.0 |"
        in lines
    )


def test_the_hosted_fleet_is_judged_against_200_agents_with_and_without_one_late_tick():
    """Issue 20: the fleet in two agent processes (n / 2 agents each), zero missed and at
    most 1% missed, against the goal of 200 hosted agents."""
    import perf_report
    import run

    def rt(n, missed, k):
        return {"agents": n, "agents_per_process": k, "ticks": 155, "missed_ticks": missed,
                "command_missed_ticks": 0, "skipped_states": 0, "late_gains": missed,
                "all_started": True, "load1": 2.0, "cpu_ms_per_agent_tick": 0.5,
                "cpu_ms_coordinator_tick": 5.0, "agent_rss_mb": 80.0,
                "cores": {"agents": 0.5, "coordinator": 0.1, "router": 0.1}}  # fmt: skip

    details = {
        "realtime20": {"runs": [rt(10, 0, 1), rt(20, 9, 1)], "max_agents": 10},
        "realtime20_hosted": {
            "runs": [rt(50, 1, 25), rt(100, 0, 50), rt(200, 155, 100)],
            "max_agents": 100,
        },
    }
    figures = run._figures(details)
    rows = perf_report.verdicts({**figures, "details": details})
    zero, one_pct = rows["realtime20_hosted"], rows["realtime20_hosted_1pct"]
    assert (zero["measured"], zero["baseline"], zero["met"]) == (100, 10, False)
    assert (one_pct["measured"], one_pct["met"]) == (100, False)
    assert "the fleet in 2 agent processes" in zero["figure"]
    lines = perf_report._md_scaling({"details": details})
    assert "| coordinator | 200 | 100 | 155 | 155 | 0 | 0 | 155 |" in "\n".join(lines)


def test_lockstep_is_reported_with_its_cpu_ceiling_and_in_one_process():
    """Issue 20: each lockstep rate beside the CPU every process spent per tick and the rate
    that CPU allows on the machine's cores; all agents in one process beside one per agent;
    the latency with the agents hosted beside the default layout."""
    import perf_report
    import run

    def lock(rate, cpu, k):
        return {"median": rate, "runs": [rate], "ticks": 300, "agents_per_process": k,
                "cpu_ms_per_tick": cpu, "cpu_ms_agents": cpu - 1.0, "cpu_ms_coordinator": 0.75,
                "cpu_ms_router": 0.25, "cpu_ceiling_ticks_per_s": 2000.0 / cpu,
                "load1": [1.5]}  # fmt: skip

    def lat(p99, k):
        chain = {"ticks": 48, "states_spread": {"p50": 1.0, "p99": 2.0},
                 "last_state_to_gains": {"p50": 3.0, "p99": 4.0},
                 "gains_to_last_command": {"p50": 0.5, "p99": 0.75}}  # fmt: skip
        run_ = {"samples": 480, "p50_ms": p99 / 2, "p99_ms": p99, "max_ms": p99 + 1,
                "chain_ms": chain}  # fmt: skip
        return {"p50": p99 / 2, "p99": p99, "agents_per_process": k, "runs": [run_],
                "load1": [1.0]}  # fmt: skip

    details = {
        "lockstep": {"4": lock(400.0, 4.0, 1), "20": lock(40.0, 40.0, 1)},
        "lockstep_hosted": {"4": lock(600.0, 2.5, 4), "20": lock(150.0, 10.0, 20)},
        "latency": lat(16.0, 1),
        "latency_hosted": lat(6.5, 10),
    }
    figures = run._figures(details)
    rows = perf_report.verdicts({**figures, "details": details, "meta": {"cpus": 2}})
    h20 = rows["lockstep_hosted_20"]
    assert (h20["measured"], h20["baseline"], h20["met"], h20["ratio"]) == (150, 40, False, 3.75)
    assert rows["lockstep_hosted_4"]["goal"] == ">= 1000 ticks/s"
    assert rows["lockstep_hosted_4"]["load1"] == "1.5"
    lh = rows["latency_hosted"]
    assert (lh["measured"], lh["baseline"], lh["met"]) == (6.5, 16.0, False)
    assert "10 agents per process" in lh["figure"]
    text = "\n".join(perf_report._md_scaling({"details": details, "meta": {"cpus": 2}}))
    assert "| 20 | 150 | 150 | - | - | 10 | 9 | 0.75 | 0.25 | 200 | 1.5 |" in text
    assert "| 4 | 400 | 400 | - | - | 4 | 3 | 0.75 | 0.25 | 500 | 1.5 |" in text
    assert "all agents in one process" in text and "on 2 cores" in text
    assert "### Realtime latency, n = 10 at 50 Hz, 10 agents per process" in text
    assert "| 1 | 480 | 3.25 | 6.5 | 7.5 | 1 / 2 | 3 / 4 | 0.5 / 0.75 | 1.0 |" in text


def _floor_only_result() -> dict:
    import run

    details = {"floor": {"10": {"agents": 10, "g_tri_edges": 30, "neighbours_of_agent_1": 5,
               "ticks": 300, "cpu_ms_per_tick": {"agent": 1.2, "agent_floor": 1.0,
               "coordinator": 2.0, "coordinator_floor": 1.0},
               "cpu_ms_per_tick_agents_median": 1.2, "agent_over_floor": 1.2,
               "coordinator_over_floor": 2.0, "load1": [0.5, 0.7]}}}  # fmt: skip
    return {**run._figures(details), "details": details, "errors": {},
            "meta": {"quick": False, "started": "2026-12-22 08:00:00 UTC", "cpus": 2,
                     "python": "3.11", "seconds": 1.0, "load1_end": 0.5}}  # fmt: skip


def test_a_saved_bench_result_rewrites_the_page_without_measuring(tmp_path, capsys):
    """``run.py --report-from``: the page from a saved result, the verdicts judged again
    (a stale "met" in the file does not survive), the hand-written analysis kept."""
    import json

    import perf_report
    import run

    saved = _floor_only_result()
    saved["goals"] = {"floor_10": {"met": False}}  # stale: 1.2 <= 1.5 is met
    (tmp_path / "r.json").write_text(json.dumps(saved))
    page = tmp_path / "P.md"
    page.write_text(f"old\n{perf_report.BEGIN}\nkept by hand\n{perf_report.END}\n")
    assert run.main(["--report-from", str(tmp_path / "r.json"), "--out", str(page)]) == 0
    text = page.read_text()
    assert "2026-12-22 08:00:00 UTC" in text and "kept by hand" in text and "old" not in text
    assert "| 10 | 30 | 5 | 300 | 1.2 | 1 | 1.2 |" in text
    row = next(line for line in text.splitlines() if "agent CPU per lockstep tick, n = 10" in line)
    assert "| yes |" in row
    assert "agent CPU per lockstep tick, n = 10" in capsys.readouterr().out  # the table


@pytest.mark.parametrize("content", ["not json", "[1, 2]", '{"meta": {}}'])
def test_a_bad_saved_result_is_one_line_and_the_page_is_untouched(tmp_path, capsys, content):
    import run

    bad, page = tmp_path / "bad.json", tmp_path / "P.md"
    bad.write_text(content)
    page.write_text("the page\n")
    assert run.main(["--report-from", str(bad), "--out", str(page)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--report-from" in err[0] and str(bad) in err[0]
    assert page.read_text() == "the page\n"


def test_a_run_that_cannot_save_its_result_still_writes_its_page(tmp_path, capsys, monkeypatch):
    """The result is saved before the page is written: a bad ``--save`` is one line and
    exit 1, and the page of the run is still written (a FAKE suite stands in: nothing is
    measured)."""
    import run

    page = tmp_path / "P.md"
    monkeypatch.setattr(
        run, "run_suite", lambda plan, log: {"details": {}, "errors": {}, "section_seconds": {}}
    )
    blocked = tmp_path / "a-file"
    blocked.write_text("")
    rc = run.main(["--write", "--out", str(page), "--save", str(blocked / "r.json")])
    err = [line for line in capsys.readouterr().err.splitlines() if "--save" in line]
    assert rc == 1 and len(err) == 1 and str(blocked / "r.json") in err[0]
    assert page.read_text().startswith("# Performance")
    good = tmp_path / "runs" / "r.json"
    assert run.main(["--no-write", "--save", str(good)]) == 0 and "meta" in good.read_text()
