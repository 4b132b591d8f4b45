"""`python -m swarm_ppo.plot`: the command of `swarm_ppo/figures/plot.py`."""

from swarm_ppo.figures.plot import main

if __name__ == "__main__":
    main()
