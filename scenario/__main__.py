"""``python -m shapeform.scenario``: print the scenario file's JSON Schema (``schema.py``),
for editors and the docs (``python -m shapeform.scenario > scenario.schema.json``)."""

from __future__ import annotations

import json
import sys

from shapeform.scenario.schema import json_schema

__all__ = ["main"]


def main() -> int:
    """Write the JSON Schema to stdout; 0."""
    sys.stdout.write(json.dumps(json_schema(), indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
