"""`python -m shapeform` is the `shapeform` console script."""

import sys

from shapeform.cli import main

sys.exit(main())
