"""`python -m swarm_ppo.curves`: the command of `swarm_ppo/figures/curves.py`."""

from swarm_ppo.figures.curves import main

if __name__ == "__main__":
    main()
