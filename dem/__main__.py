"""``python -m dem``: the command line of the scenes (:mod:`dem.scenes.cli`)."""
import sys

from .scenes.cli import main

if __name__ == "__main__":
    sys.exit(main())
