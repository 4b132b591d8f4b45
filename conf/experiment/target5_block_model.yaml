# @package _global_
# The shipped experiments/models/target5_block.pt (experiments/models/README.md): target5_block (10 particles, random
# targets, crowded 10^3 maps, obstacles=block) learnt from the oracle alone, no PPO (`python -m swarm_ppo.imitate`):
# cloned from its fewest-steps plans with every optimal action as the label (imitate.labels=optimal_set), then one
# DAgger round (`dagger1sets` seed 1, experiments/targets.md). Evaluated, as reported, with no return to a visited
# state (eval.avoid_revisits: without it the greedy policy deadlocks on ~0.07 of the maps). experiment=target5_block
# itself stays without the rule and with imitate's defaults, as its other runs were measured.
#   python -m swarm_ppo.imitate experiment=target5_block_model seed=1 torch_threads=1  # target5_block.pt's training
#   python -m swarm_ppo.evaluate experiment=target5_block_model eval.checkpoint=experiments/models/target5_block.pt \
#     eval.num_maps=200 torch_threads=1                                                 # its reported row
defaults:
  - target5_block
  - _self_
experiment_name: target5_block_model
imitate:
  dagger_rounds: 1
  labels: optimal_set
eval:
  avoid_revisits: true
