"""``python -m acoustix``: the same as the ``acoustix`` command."""

import sys

from acoustix.cli.main import main

if __name__ == "__main__":
    sys.exit(main())
