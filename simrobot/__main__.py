"""``python -m simrobot``: the simulated robot as its own process (see :func:`simrobot.robot.main`)."""

import sys

from simrobot.robot import main

sys.exit(main())
