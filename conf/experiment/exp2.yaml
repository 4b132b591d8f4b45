# @package _global_
# Experiment 2, environment scale (paper §4.2)
defaults:
  - override /data: room20
  - override /model: doubled
experiment_name: exp2
env:
  num_particles: 3
  start_box: 2
  max_steps: 100
ppo:
  total_episodes: 160000
  entropy_coef: 0.0008
