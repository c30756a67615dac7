"""``python -m visc``: the same as the ``visc`` console script."""

import sys

from visc.cli import main

sys.exit(main())
