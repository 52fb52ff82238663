"""Paired comparison of two agents from a runs.csv: ``python eval/compare.py RUNS.csv --agent A --baseline B``.

A thin entry point over ``mars_gym.evaluation.compare``.
"""

import sys

from mars_gym.evaluation.compare import main

if __name__ == "__main__":
    sys.exit(main())
