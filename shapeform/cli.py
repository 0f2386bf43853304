"""The `shapeform` command line: one subcommand per module in `shapeform.commands`.

Each command module defines ``register(subparsers) -> None``; the parser it adds sets
``func`` (``(argparse.Namespace) -> int``). Argument parsing happens only here and in
those modules; processes receive typed configs.
"""

from __future__ import annotations

import argparse
import importlib
import sys

__all__ = ["main", "build_parser", "COMMAND_MODULES"]

#: Command modules under ``shapeform.commands``, in the order `--help` lists them.
COMMAND_MODULES: tuple[str, ...] = (
    "simulate",
    "demo",
    "localize",
    "router",
    "agent",
    "coordinator",
    "localizer",
    "bridge",
    "up",
    "e4",
    "record",
    "replay",
    "analyze",
    "compose",
    "ping",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="shapeform",
        description="Shape-only formation control for UAV teams (Huang, Yu, Wu).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMAND_MODULES:
        module = importlib.import_module(f"shapeform.commands.{name}")
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
