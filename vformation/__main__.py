"""``python -m vformation``: the ``vformation`` command (see :mod:`vformation.cli`)."""

import sys

from vformation.cli import main

if __name__ == "__main__":
    sys.exit(main())
