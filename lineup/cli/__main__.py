"""``python -m lineup.cli``: the library's commands (no server commands)."""

import sys

from . import main

sys.exit(main())
