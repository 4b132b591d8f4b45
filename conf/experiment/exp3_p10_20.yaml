# @package _global_
# Experiment 3, swarm size (paper §4.3): "all results were similarly replicated for the larger 20^3
# environment": exp2 settings with 10 particles and k = 3
defaults:
  - override /data: room20
  - override /model: doubled
experiment_name: exp3_p10_20
env:
  num_particles: 10
  start_box: 3
  max_steps: 100
ppo:
  total_episodes: 160000
  entropy_coef: 0.0008
