"""``python -m lineup_server``: the ``lineup`` console script."""

import sys

from .cli import main

sys.exit(main())
