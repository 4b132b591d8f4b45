# @package _global_
# PPO fine-tuning of a clone under drift (issue 44, experiments/flow.md): flow_vessels' maps, randomised drift and
# rewards, started from the network `python -m swarm_ppo.imitate imitate.teacher=drift_track` fitted (ppo.init_policy,
# one clone per seed), its critic fitted alone for the first iterations (imitation fits none). No decision-time rule
# in training or evaluation: the clone learned from a teacher that runs with none, and the shield would forbid the
# dives through the rock it copies. The question it asks: does PPO's collision penalty teach the clone to deliver the
# swarm cleanly without losing the dose? A third of flow_vessels' learning rate, so the first updates do not undo
# the clone.
#   python -m swarm_ppo.train experiment=flow_vessels_finetune seed=0 \
#       ppo.init_policy=experiments/results/flow/flow_vessels_track1_seed0/policy.pt
defaults:
  - flow_vessels
  - _self_
experiment_name: flow_vessels_finetune
ppo:
  total_episodes: 8000
  learning_rate: 1e-4
  critic_warmup_iterations: 20
  shield: false
  stack_descend: false
eval:
  shield: false
  stack_descend: false
  avoid_revisits: false
