# @package _global_
# Our navigation recipe (experiments/nav.md) on experiment 2's setting: 20^3 maps, <= 15 obstacles of <= 4
# voxels, 3 particles, 100 steps. The ego network does not depend on the map size.
defaults:
  - override /data: room20
experiment_name: nav2
env:
  num_particles: 3
  start_box: 2
  max_steps: 100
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
