"""The training command: ``python -m train --config train/configs/e2e.yaml [--out runs/NAME] [--set KEY=VALUE ...]``,
``python -m train --resume runs/NAME``.

One command for every way a policy is trained here, as the config says: DAgger imitation from the PID teacher
(``imitation``), PPO or SAC (``algo``, ``total_timesteps``), or imitation followed by either. The implementation is
:mod:`train.ppo` (``python -m train.ppo`` is the same command).
"""

from __future__ import annotations

import sys

from train.ppo import main

if __name__ == "__main__":
    sys.argv[0] = "python -m train"  # argparse's program name in --help and usage errors
    sys.exit(main())
