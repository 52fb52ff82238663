"""Decision cost of the agents: ``python eval/decision_cost.py [--map M] [--agents A ...]``.

A thin entry point over ``mars_gym.evaluation.decision_cost``.
"""

import sys

from mars_gym.evaluation.decision_cost import main

if __name__ == "__main__":
    sys.exit(main())
