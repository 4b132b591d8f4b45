# @package _global_
# Experiment 5, crowded environments (paper §4.5), 20^3: 38 obstacles of <= 5 voxels, swarms of
# 10-20 particles, evaluated with models that never saw such maps (exp3's 10-particle model).
#   python -m swarm_ppo.evaluate experiment=exp5_20 eval.checkpoint=outputs/exp3_p10_20/seed0/<run>
#   python -m swarm_ppo.evaluate experiment=exp5_20 eval.controller=corner   (and follow_path, oracle)
defaults:
  - override /data: crowded20
  - override /model: doubled
experiment_name: exp5_20
env:
  num_particles: 10
  start_box: 3
  max_steps: 100
eval:
  particles: [10, 15, 20]
  num_maps: 100
