# @package _global_
# Our navigation recipe (experiments/nav.md) on experiment 5's crowded 10^3 maps: 15 obstacles of <= 4 voxels,
# swarms of 10 particles from {0..3}^3 in training, evaluated with 10, 15 and 20. Unlike the paper's exp5 the
# policy trains on crowded maps (where collisions are common); the maps it is evaluated on are held out.
defaults:
  - override /data: crowded10
experiment_name: nav5
env:
  num_particles: 10
  start_box: 3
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
  total_episodes: 60000  # the curves still rise at 30,000 (experiments/nav.md)
  learning_rate: 3e-4
  entropy_coef: 0.01
eval:
  particles: [10, 15, 20]
