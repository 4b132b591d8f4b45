# @package _global_
# Our navigation recipe (experiments/nav.md) on experiment 1's maps and swarm: 10^3, <= 8 obstacles of <= 3
# voxels, 2 particles, 50 steps. Every key it sets is documented in docs/paper.md (paper vs ours).
defaults:
  - override /data: room10
experiment_name: nav1
env:
  num_particles: 2
  start_box: 2
  max_steps: 50
  obs: ego
  reward_potential: 1.0
  reward_distance: 0.0
  reward_path: 0.0
  reward_collision: -10.0
  reward_target: 10.0
  delivered_reward: once
model:
  conv_channels: [16, 32]
  feature_dim: 64
  head_dim: 64
  value_head: linear
ppo:
  total_episodes: 30000
  learning_rate: 3e-4
  entropy_coef: 0.01
