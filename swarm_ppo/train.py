"""`python -m swarm_ppo.train`: the command of `swarm_ppo/learn/train.py`."""

from swarm_ppo.learn.train import main

if __name__ == "__main__":
    main()
