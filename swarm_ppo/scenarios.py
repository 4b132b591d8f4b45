"""`python -m swarm_ppo.scenarios`: the command of `swarm_ppo/maps/scenarios.py`."""

import sys

from swarm_ppo.maps.scenarios import main

if __name__ == "__main__":
    main(sys.argv[1:])
