"""``python -m windward.cli ...``: the ``windward`` command."""

import sys

from windward.cli import main

sys.exit(main())
