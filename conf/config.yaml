# Defaults live in the typed dataclasses of swarm_ppo/config.py; this file only selects groups.
defaults:
  - config_schema
  - env: paper
  - data: random
  - model: paper
  - ppo: paper
  - logger: default
  - compute: paper
  - _self_
  - experiment: null

hydra:
  run:
    # experiment, seed and a microsecond timestamp: two runs never share a directory
    dir: outputs/${experiment_name}/seed${seed}/${now:%Y%m%d-%H%M%S-%f}
  sweep:
    dir: multirun/${experiment_name}/${now:%Y%m%d-%H%M%S-%f}
    subdir: job${hydra.job.num}_seed${seed}
  job:
    chdir: false
