# @package _global_
# Experiment 1, baseline system (paper §4.1)
defaults:
  - override /data: room10
experiment_name: exp1
env:
  num_particles: 2
  start_box: 2
  max_steps: 50
ppo:
  total_episodes: 30000
  entropy_coef: 0.002
