# @package _global_
# The shipped experiments/models/nav_mixed.pt (experiments/models/README.md): nav_mixed's maps, network and rewards,
# trained and evaluated as that file was (free-path seed 1, experiments/nav_scale.md). The views show the free-path
# cost-to-go (env.potential_collision_cost=100: a collision is priced above every detour, so D's descent goes
# through doors, not walls); training samples among the one-step shield's safe moves (ppo.shield) and evaluation
# applies the same shield (eval.shield). experiment=nav_mixed itself stays the unshielded recipe on the usual field
# (D priced at 10), which the ablations of experiments/nav_scale.md and experiment=nav_scale build on.
#   python -m swarm_ppo.train experiment=nav_mixed_model seed=1 torch_threads=1      # nav_mixed.pt's training config
#   python -m swarm_ppo.evaluate experiment=nav_mixed_model seed=1 eval.checkpoint=experiments/models/nav_mixed.pt \
#     eval.num_maps=200 torch_threads=1                                               # its reported row
# The two other decision-time rules (eval.stack_descend, eval.avoid_revisits) lift it further and are given on the
# command line where a report uses them; experiment=nav_scale is the recipe that trains with the hand-off.
defaults:
  - nav_mixed
  - _self_
experiment_name: nav_mixed_model
env:
  potential_collision_cost: 100.0
ppo:
  shield: true
eval:
  shield: true
