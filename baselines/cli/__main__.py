"""``python -m baselines.cli``: the ``nbt-bench`` command line (:func:`baselines.cli.main`)."""

import sys

from baselines.cli import main

if __name__ == "__main__":
    sys.exit(main())
