"""`python -m swarm_ppo.imitate`: the command of `swarm_ppo/learn/imitate.py`."""

from swarm_ppo.learn.imitate import main

if __name__ == "__main__":
    main()
