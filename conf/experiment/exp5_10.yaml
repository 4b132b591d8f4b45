# @package _global_
# Experiment 5, crowded environments (paper §4.5), 10^3: 15 obstacles of <= 4 voxels, swarms of
# 10-20 particles, evaluated with models that never saw such maps (exp3's 10-particle model).
#   python -m swarm_ppo.evaluate experiment=exp5_10 eval.checkpoint=outputs/exp3_p10_10/seed0/<run>
#   python -m swarm_ppo.evaluate experiment=exp5_10 eval.controller=corner   (and follow_path, oracle)
defaults:
  - override /data: crowded10
  - override /model: doubled
experiment_name: exp5_10
env:
  num_particles: 10
  start_box: 3
  max_steps: 50
eval:
  particles: [10, 15, 20]
  num_maps: 100
