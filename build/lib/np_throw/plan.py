"""``python -m np_throw.plan``: plan a throw, gate it and export it (see :mod:`np_throw.planning.plan`)."""

import sys

from np_throw.planning.plan import main

if __name__ == "__main__":
    sys.exit(main())
