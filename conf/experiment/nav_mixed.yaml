# @package _global_
# Our navigation recipe (nav5's keys) on mixed 20^3 maps (issue 21): each training map is a blob field (up to 60
# blobs of <= 4 voxels, the density of experiments/nav_scale.md's blobs20), a building or a vessel network
# (data.generator=mixed, docs/maps.md), so the policy meets walls with doors and one-voxel pipes while it learns.
# Swarms of 10 from {0..3}^3 in training; evaluated on held-out maps with 3 and 10 particles. The step budget is
# the paper's n + m + l + 20. `ppo.shield=true` trains it under the one-step shield (docs/paper.md).
data:
  size: [20, 20, 20]
  generator: mixed
  max_obstacles: 60
  max_obstacle_size: 4
experiment_name: nav_mixed
env:
  num_particles: 10
  start_box: 3
  max_steps: null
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
  total_episodes: 60000
  learning_rate: 3e-4
  entropy_coef: 0.01
eval:
  particles: [3, 10]
