"""Learning curves of training runs: ``python train/plot_curve.py RUN ... --out FILE.png``.

A thin entry point over ``mars_gym.training.plot_curve``.
"""

import sys

from mars_gym.training.plot_curve import main

if __name__ == "__main__":
    sys.exit(main())
