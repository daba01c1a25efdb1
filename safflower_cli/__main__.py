"""`python -m safflower_cli ...`: the `safflower` console script."""

from __future__ import annotations

import sys

from safflower_cli.main import main

sys.exit(main())
