# SPDX-License-Identifier: GPL-3.0-or-later
"""``python -m addon ...``: the BumpKit command line."""

import sys

from .cli import main

sys.exit(main())
