"""``python -m indoorpose``: the command line (as ``indoorpose``)."""

import sys

from indoorpose.cli.main import main

if __name__ == "__main__":
    sys.exit(main())
