"""Bad input never gives a traceback (issue 14): exit 2 and one line naming the file or
flag, nothing written half-way. The inputs listed in the issue, each through the CLI
(``shapeform.cli.main``); ``test_cli_fuzz.py`` feeds random ones to the real CLI process."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from shapeform.recording import RunWriter

from shapeform import cli
from tests.analysis.synthetic import euler_reference, write_synthetic

ROOT = Path(__file__).resolve().parents[2]
E1 = ROOT / "scenarios" / "paper-e1.toml"


def _one_line_error(capsys: pytest.CaptureFixture[str], *needles: str) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("shapeform: error: "), err
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


@pytest.mark.parametrize(
    "scales, needle",
    [
        ("nan:0.9:0.1", "START, STOP and STEP must be finite numbers"),
        ("0.1:inf:0.1", "START, STOP and STEP must be finite numbers"),
        ("0.1:0.9:0", "STEP > 0"),
        ("0.1:0.9:-0.1", "STEP > 0"),
        ("1e-300:1:1e-300", "more than the limit of 1000"),
        ("0.1:1e300:1e-300", "STOP must be at most 1e+12"),
        ("0.1:0.9", "expected START:STOP:STEP"),
    ],
)
def test_scan_scales_that_cannot_be_scanned(capsys, scales, needle):
    assert cli.main(["scan", str(E1), "--scales", scales, "--duration", "0.1"]) == 2
    _one_line_error(capsys, "--scales", needle)


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Path:
    scenario, traj = euler_reference(E1, {"duration": 1.0})
    path = tmp_path_factory.mktemp("rec") / "run.mcap"
    return write_synthetic(path, scenario, traj).path


def _chunk_offset(path: Path) -> int:
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        return make_reader(f).get_summary().chunk_indexes[0].chunk_start_offset


def _corrupt(src: Path, dst: Path, at: int) -> Path:
    data = bytearray(src.read_bytes())
    data[at] ^= 0xFF
    dst.write_bytes(bytes(data))
    return dst


@pytest.mark.parametrize("command", ["analyze", "replay"])
@pytest.mark.parametrize(
    "case, needle",
    [
        ("empty", "0 bytes"),
        ("text", "not an MCAP file"),
        ("directory", "is a directory, not a recording"),
        ("missing", "no such recording"),
        ("bad chunk crc", "no tick has the State"),  # the only chunk is skipped, and said so
        ("bad zstd frame", "no tick has the State"),
        ("no shapeform channels", "no scenario stored"),
        ("another scenario version", "the stored scenario does not load"),
    ],
)
def test_files_that_are_no_usable_recording(tmp_path, capsys, recording, command, case, needle):
    path = tmp_path / "in.mcap"
    chunk = _chunk_offset(recording)
    if case == "empty":
        path.write_bytes(b"")
    elif case == "text":
        path.write_text("name = 'not mcap'\n")
    elif case == "directory":
        path.mkdir()
    elif case == "bad chunk crc":  # the chunk's uncompressed_crc field (opcode, length, 4 x u64)
        _corrupt(recording, path, chunk + 1 + 8 + 8 + 8 + 8)
    elif case == "bad zstd frame":  # the zstd frame's magic, after "zstd" and records_len
        _corrupt(recording, path, chunk + 1 + 8 + 8 + 8 + 8 + 4 + 4 + 4 + 8 + 1)
    elif case == "no shapeform channels":
        with RunWriter(path, fsync=False):
            pass
    elif case == "another scenario version":
        with RunWriter(path, fsync=False) as w:
            w.add_scenario(E1.read_text() + "[control2]\nwarp = 9\n", "0123456789abcdef")
    argv = [command, str(path)] + (["--connect", "tcp/127.0.0.1:9"] if command == "replay" else [])
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    errors = [line for line in err.splitlines() if line.startswith("shapeform: error: ")]
    assert len(errors) == 1, err
    if command == "analyze" or case in ("empty", "text", "directory", "missing"):
        assert needle in errors[0] or (command == "replay" and case == "empty"), errors[0]
    if case.startswith("bad"):
        assert "1 corrupt chunk(s) skipped" in err


def test_a_corrupt_chunk_of_a_whole_file_is_skipped_and_reported(tmp_path, capsys):
    """Before: mcap's CRCValidationError or zstd's ZstdError escaped as a traceback (CRCs are
    checked lazily, while iterating, outside every try)."""
    scenario, traj = euler_reference(E1, {"duration": 2.0})
    path = tmp_path / "many.mcap"
    write_synthetic(path, scenario, traj)
    # rewrite it with many small chunks, then break one in the middle
    from shapeform.recording import read_run

    run = read_run(path)
    small = tmp_path / "small.mcap"
    with RunWriter(small, chunk_size=4096, fsync=False) as w:
        info = run.scenario
        w.add_scenario(info.toml_text, info.hash, overrides=info.overrides, fleet=info.fleet)
        for m in run.iter_messages(decode=False):
            channel = run.channel(m.topic)
            from shapeform.recorder.process import classify

            w.register_channel(m.topic, *classify(m.topic))
            w.write(m.topic, m.data, log_time_ns=m.log_time_ns, publish_time_ns=m.publish_time_ns,
                    sequence=m.sequence)  # fmt: skip
            assert channel is not None
    from mcap.reader import make_reader

    with open(small, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    assert len(chunks) > 4
    middle = chunks[len(chunks) // 2]
    broken = _corrupt(
        small, tmp_path / "broken.mcap", middle.chunk_start_offset + middle.chunk_length - 3
    )
    assert cli.main(["analyze", str(broken), "--json"]) == 0
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err
    assert "1 corrupt chunk(s) skipped; analysed the rest" in captured.err
    assert '"missing_states": 0' not in captured.out  # the lost chunk's States are missing


@pytest.mark.parametrize(
    "target, needle",
    [
        ("figure.xyz", "unknown figure format '.xyz'"),
        ("figure", "unknown figure format '(no extension)'"),
        ("a-file/figure.png", "is not a directory"),
        ("adir", "is a directory"),
    ],
)
def test_plot_to_a_path_that_cannot_be_written(tmp_path, capsys, recording, target, needle):
    (tmp_path / "a-file").write_text("x")
    (tmp_path / "adir.png").mkdir()
    out = tmp_path / (target + ".png" if target == "adir" else target)
    before = sorted(os.listdir(tmp_path))
    assert cli.main(["analyze", str(recording), "--plot", str(out)]) == 2
    _one_line_error(capsys, "--plot", needle)
    assert sorted(os.listdir(tmp_path)) == before  # nothing written half-way


def test_csv_into_a_file_is_refused_before_any_work(tmp_path, capsys, recording):
    (tmp_path / "taken").write_text("x")
    assert cli.main(["analyze", str(recording), "--csv", str(tmp_path / "taken")]) == 2
    _one_line_error(capsys, "--csv", "exists and is not a directory")
    assert cli.main(["analyze", str(recording), "--csv", str(tmp_path / "taken" / "sub")]) == 2
    _one_line_error(capsys, "--csv", "is not a directory")


def test_a_failed_figure_write_leaves_nothing_behind(tmp_path, monkeypatch, recording):
    from shapeform.app.analysis import AnalysisError, analyze_run, load_recording, plots

    analysis = analyze_run(load_recording(recording))

    def full_disk(self, path, **_kw):
        Path(path).write_bytes(b"half a PNG")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(plots.plt.Figure, "savefig", full_disk)
    with pytest.raises(AnalysisError, match="cannot write: No space left on device"):
        plots.plot_run(analysis, tmp_path / "run.png")
    assert os.listdir(tmp_path) == []


def test_replay_numbers_that_cannot_work(capsys, recording):
    for flag, value, needle in (("--speed", "nan", "--speed must be a finite number > 0"),
                                ("--speed", "inf", "--speed must be a finite number > 0"),
                                ("--wait-subscribers", "inf",
                                 "--wait-subscribers must be a finite")):  # fmt: skip
        assert cli.main(["replay", str(recording), flag, value]) == 2
        _one_line_error(capsys, needle)


def test_up_refuses_a_record_path_it_cannot_create_before_it_starts_anything(tmp_path, capsys):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    run_dir = tmp_path / "run"
    code = cli.main(
        ["up", str(E1), "--run-dir", str(run_dir), "--record", str(blocker / "sub" / "run.mcap")]
    )
    assert code == 2
    _one_line_error(capsys, "--record", "a-file")
    assert not (run_dir / "up.log").exists() and not (run_dir / "logs").exists()
