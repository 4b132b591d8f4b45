"""`python -m swarm_ppo.aggregate`: the command of `swarm_ppo/figures/aggregate.py`."""

from swarm_ppo.figures.aggregate import main

if __name__ == "__main__":
    main()
