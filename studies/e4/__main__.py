"""``python -m studies.e4``: the E4 study (studies/e4/cli.py)."""

import sys

from studies.e4.cli import main

__all__: list[str] = []

sys.exit(main())
