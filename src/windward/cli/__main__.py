"""``python -m windward.cli ...``: the ``windward`` command."""

import sys

from windward.cli import main

if __name__ == "__main__":  # importing this module (doctest discovery) must not run the CLI
    sys.exit(main())
