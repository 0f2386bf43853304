"""``shapeform replay RUN.mcap``: republish a recording on the bus (DESIGN.md §3).

Safety rule: the traffic goes to the fleet ``replay-<fleet>`` unless ``--fleet`` names
another one, so that a live bridge never acts on replayed commands (see
``recorder.replay``).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from shapeform.commands.common import add_bus_args, bus_config_from_args
from shapeform.commands.scenario_args import fail
from shapeform.commands.view import add_foxglove_arg
from shapeform.errors import ShapeformError, UsageError
from shapeform.recorder.replay import REPLAY_PREFIX, ReplayConfig, main
from shapeform.viewer.endpoint import parse_endpoint

__all__ = ["register", "run"]

_DESCRIPTION = f"""\
Republish the samples of a recording byte for byte, with their recorded relative timing
(receive times) divided by --speed, and report the messages per channel.

Safety rule: by default the key prefix shapeform/<fleet>/ is rewritten to
shapeform/{REPLAY_PREFIX}<fleet>/, so live processes of <fleet> (a bridge to real
autopilots!) never act on replayed commands. Replaying onto the recorded fleet needs
--allow-recorded-fleet. Payloads are unchanged: their headers still carry the recorded
scenario hash, senders and sequence numbers. Derived (Foxglove) channels are skipped.
A cut file is replayed up to its last complete chunk.

With --foxglove [HOST:]PORT nothing goes on the bus: the recording is served as the live
view (the channels of shapeform view) at its recorded timing, after a client subscribes
(at most --wait-subscribers s when given)."""


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "replay",
        help=f"republish a recording on the bus (under fleet {REPLAY_PREFIX}<fleet> by default)",
        description=_DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("run", metavar="RUN.mcap", type=Path, help="a file written by shapeform record")
    p.add_argument(
        "--speed", type=float, default=1.0, help="time scale: 2 replays twice as fast (default 1)"
    )
    p.add_argument(
        "--loop", action="store_true", help="replay again and again until SIGINT/SIGTERM"
    )
    p.add_argument(
        "--allow-recorded-fleet",
        dest="allow_recorded_fleet",
        action="store_true",
        help="allow --fleet to be the recorded fleet itself (live processes will act on it)",
    )
    p.add_argument(
        "--wait-subscribers",
        dest="wait_subscribers",
        type=float,
        default=None,
        metavar="SECONDS",
        help="wait at most this long for a subscriber before the first message (default 1; "
        "with --foxglove: until a client subscribes)",
    )
    add_foxglove_arg(
        p, default=None, frame_hz_help="with --foxglove: view frames per recorded second at most"
    )
    add_bus_args(p)
    p.set_defaults(func=run)
    for action in p._actions:
        if action.dest == "fleet":
            action.help = f"fleet to publish under (default {REPLAY_PREFIX}<recorded fleet>)"


def _check_args(args: argparse.Namespace) -> None:
    """UsageError for a RUN.mcap that is no file, or a non-finite/non-positive number."""
    if args.run.is_dir():
        raise UsageError(f"{args.run}: is a directory, not a recording (give the .mcap file)")
    if not args.run.is_file():
        raise UsageError(f"{args.run}: no such recording")
    if not (math.isfinite(args.speed) and args.speed > 0):
        raise UsageError(f"--speed must be a finite number > 0, found {args.speed}")
    if args.wait_subscribers is not None and not math.isfinite(args.wait_subscribers):
        raise UsageError(
            f"--wait-subscribers must be a finite number of s, found {args.wait_subscribers}"
        )


def _run_view(args: argparse.Namespace) -> int:
    """``--foxglove``: the recording as the live view (``viewer.replay``), no bus session."""
    from shapeform.app.analysis.recording import scenario_of
    from shapeform.recording.reader import read_run, recorded_fleet
    from shapeform.viewer.replay import ViewReplayConfig
    from shapeform.viewer.replay import main as view_main

    endpoint = parse_endpoint(args.foxglove)
    run_file = read_run(args.run)
    notice = run_file.cut_notice()
    if notice:
        print(f"replay: {notice}", file=sys.stderr, flush=True)
    wait = args.wait_subscribers
    config = ViewReplayConfig(
        run=run_file, scenario=scenario_of(run_file), fleet=recorded_fleet(run_file),
        endpoint=endpoint, speed=args.speed, loop=args.loop, frame_hz=args.frame_hz,
        wait_client_s=None if wait is None else max(0.0, wait),
    )  # fmt: skip
    return view_main(config)


def run(args: argparse.Namespace) -> int:
    _check_args(args)
    if args.foxglove is not None:
        try:
            return _run_view(args)
        except (ShapeformError, OSError) as exc:
            return fail(f"replay: {exc}", exc=exc)
    try:
        config = ReplayConfig(
            path=args.run, bus=bus_config_from_args(args), speed=args.speed, fleet=args.fleet,
            loop=args.loop, allow_recorded_fleet=args.allow_recorded_fleet,
            wait_subscribers_s=(
                1.0 if args.wait_subscribers is None else max(0.0, args.wait_subscribers)
            ),
        )  # fmt: skip
        return main(config)
    except (ShapeformError, OSError) as exc:
        return fail(f"replay: {exc}", exc=exc)
