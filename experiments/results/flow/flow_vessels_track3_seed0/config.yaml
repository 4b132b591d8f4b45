data:
  size:
  - 20
  - 20
  - 20
  generator: tunnels
  max_obstacles: 60
  min_obstacle_size: 1
  max_obstacle_size: 4
  num_maps: 1000
  planner: astar
  path_cost: moves
  corner_cutting: true
  footprint:
  - 1
  - 1
  - 1
  seed: 0
  path: null
  source: null
  crop: null
  clear_corners: false
  out: data/${experiment_name}_seed${data.seed}.npz
  overwrite: false
env:
  num_particles: 10
  start_box: 3
  max_steps: 200
  moves: paper12
  obstacles: pass
  obs: ego
  starts: random
  reward_target: 10.0
  reward_path: 0.0
  reward_collision: -10.0
  reward_distance: 0.0
  delivered_reward: once
  target: random
  target_point: null
  reward_potential: 1.0
  potential_gamma: 0.99
  potential_collision_cost: 100.0
  ego_radius: 2
  ego_field: true
  flow_strength: 1.0
  flow_inlet: start
  brownian: 0.2
  actuation_error: 0.1
  drift_randomise: true
  ego_flow: true
model:
  kernel_size: 3
  conv_channels:
  - 16
  - 32
  feature_dim: 64
  head_dim: 64
  value_head: linear
ppo:
  total_episodes: 20000
  num_envs: 64
  rollout_steps: 64
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: 0.0003
  clip_eps: 0.2
  value_coef: 0.5
  entropy_coef: 0.01
  epochs: 4
  minibatches: 4
  max_grad_norm: 0.5
  normalize_advantages: true
  normalize_rewards: true
  shield: true
  stack_descend: true
compute:
  precision: fp32
  channels_last: false
  inference_chunk: 0
  microbatch_size: 0
  rollout_storage: obs
  particle_windows: false
logger:
  log_every_episodes: 100
  checkpoint_every_iterations: 50
  progress: false
  tensorboard: true
eval:
  controller: checkpoint
  checkpoint: null
  greedy: false
  shield: true
  avoid_revisits: true
  stack_descend: true
  num_maps: 100
  data_seed: 1000003
  particles:
  - 10
  num_envs: 100
  oracle_budget: 200000
  oracle_mpc_budget: 20000
  record_dose: true
  drift_aware: true
  oracle_objective: collisions
  timing: false
  report: null
  out: eval.json
  maps: null
  allow_training_maps: false
imitate:
  episodes: 800
  dagger_rounds: 3
  dagger_episodes: 200
  epochs: 10
  batch_size: 256
  learning_rate: 0.001
  oracle_budget: 200000
  shield: false
  labels: action
  teacher: drift_track
experiment_name: flow_vessels
seed: 0
device: cpu
torch_threads: 1
resume: null
experiment: null
