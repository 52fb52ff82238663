"""Reproduce the paper's comparison (Tables 4-6, Figures 6-7) for every agent: ``python eval/eval.py``.

A thin entry point over ``mars_gym.evaluation.cli`` (see its docstring, or ``--help``).
"""

import sys

from mars_gym.evaluation.cli import main

if __name__ == "__main__":
    sys.exit(main())
