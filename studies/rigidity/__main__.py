"""``python -m studies.rigidity rigid|topology|page``: docs/RIGIDITY.md."""

import sys

from studies.rigidity.cli import main

__all__: list[str] = []

sys.exit(main())
