# @package _global_
# Targets anywhere (issue 22, docs/targets.md): nav5's navigation recipe with a random target per episode, a free
# voxel outside the start box, on experiment 5's crowded maps, 10 particles from {0..3}^3, obstacles=block. Evaluated on
# held-out maps, whose targets are held out with them.
defaults:
  - override /data: crowded10
experiment_name: target5_block
env:
  num_particles: 10
  start_box: 3
  max_steps: 50
  obstacles: block
  target: random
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
  oracle_objective: steps  # block mode: Min-Gathering, fewest steps (issue 22); a refused move may gather the swarm
