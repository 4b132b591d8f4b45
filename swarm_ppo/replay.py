"""`python -m swarm_ppo.replay`: the command of `swarm_ppo/evaluation/replay.py`."""

from swarm_ppo.evaluation.replay import main

if __name__ == "__main__":
    main()
