"""Decision cost of the agents: ``python eval/bench_agents.py [--map M] [--agents A ...]``.

A thin entry point over ``mars_gym.benchmark.bench_agents``.
"""

import sys

from mars_gym.benchmark.bench_agents import main

if __name__ == "__main__":
    sys.exit(main())
