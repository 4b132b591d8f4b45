# @package _global_
# Experiment 3, swarm size (paper §4.3): exp1 settings with 5 particles and k = 3, on 10^3.
# Doubled network: paper §3.3 doubles it for every experiment after the baseline.
defaults:
  - override /data: room10
  - override /model: doubled
experiment_name: exp3_p5_10
env:
  num_particles: 5
  start_box: 3
  max_steps: 50
ppo:
  total_episodes: 30000
  entropy_coef: 0.002
