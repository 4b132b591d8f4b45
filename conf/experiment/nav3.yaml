# @package _global_
# Our navigation recipe (experiments/nav.md) on experiment 3's setting: exp1's 10^3 maps, 10 particles from
# {0..2}^3, 50 steps, 30,000 episodes (the paper's exp3 run destabilised around episode 22,500).
defaults:
  - override /data: room10
experiment_name: nav3
env:
  num_particles: 10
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
