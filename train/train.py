"""Train the PPO marker selector: ``python train/train.py [--config C] [--run DIR] [--resume]``.

A thin entry point over ``mars_gym.training.train`` (see its docstring, or ``--help``); installed,
the same command is ``mars-gym-train``.
"""

import sys

from mars_gym.training.train import main

if __name__ == "__main__":
    sys.exit(main())
