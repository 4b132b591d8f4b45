"""`python -m swarm_ppo.evaluate`: the command of `swarm_ppo/evaluation/evaluate.py`."""

from swarm_ppo.evaluation.evaluate import main

if __name__ == "__main__":
    main()
