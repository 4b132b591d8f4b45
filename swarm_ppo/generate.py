"""`python -m swarm_ppo.generate`: the command of `swarm_ppo/maps/generate.py`."""

from swarm_ppo.maps.generate import main

if __name__ == "__main__":
    main()
