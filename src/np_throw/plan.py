"""``python -m np_throw.plan``: plan a throw, gate it and export it (see :mod:`np_throw.planning.plan`)."""

import sys

from np_throw.cli import run_main
from np_throw.planning.plan import main

if __name__ == "__main__":
    run_main(lambda: sys.exit(main()))  # Ctrl-C: one line 'interrupted', 130
