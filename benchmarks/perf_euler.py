"""In-process Euler step rate: ``formation.simulate.simulate_euler`` steps per second.

The limit for lockstep: a distributed lockstep tick does the same arithmetic (the
coordinator's weights, each agent's row of the velocity) plus the bus. Measured on
paper E1 and on the Henneberg scenarios of ``benchmarks/perf_distributed.py`` at n = 4, 10, 20, 50.
The timed call includes ``simulate_euler``'s metrics pass (one more weights evaluation
per sample), so the pure step rate is about twice the figure.

Usage: ``.venv/bin/python benchmarks/perf_euler.py [--steps N]``.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import perf_common  # noqa: F401  (sys.path for the siblings)
from perf_distributed import write_scenario
from shapeform.formation.simulate import simulate_euler
from shapeform.scenario import load_scenario
from shapeform.scenario.law import law_for

__all__ = ["SIZES", "E1", "steps_per_s", "measure", "main"]

SIZES = (4, 10, 20, 50)
E1 = perf_common.HERE.parent / "scenarios" / "paper-e1.toml"


def steps_per_s(path: Path, *, steps: int, repeats: int = 3) -> float:
    """Median over ``repeats`` of ``steps / wall time`` of one ``simulate_euler`` call."""
    sc = load_scenario(path)
    law = law_for(sc)
    dt = sc.control.dt
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        simulate_euler(law, sc.initial, duration=steps * dt, dt=dt)
        rates.append(steps / (time.perf_counter() - t0))
    return perf_common.median(rates)


def measure(*, steps: int = 1000, sizes: tuple[int, ...] = SIZES) -> dict[str, float]:
    """``{"E1": rate, "10": rate, ...}`` in steps/s."""
    out = {"E1": steps_per_s(E1, steps=steps)}
    with tempfile.TemporaryDirectory(prefix="shapeform-euler-") as tmp:
        for n in sizes:
            out[str(n)] = steps_per_s(
                write_scenario(Path(tmp), n, duration=1.0, mode="lockstep"), steps=steps
            )
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1000)
    args = parser.parse_args(argv)
    print(json.dumps(measure(steps=args.steps)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
