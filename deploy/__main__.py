"""``python -m deploy``: the robot runtime on the robot (:mod:`deploy.cli`)."""

import sys

from deploy.cli import main

if __name__ == "__main__":
    sys.exit(main())
