# @package _global_
# Navigation at scale (issue 21, experiments/nav_scale.md): nav_mixed's maps, network and rewards, trained and
# evaluated as the shipped experiments/models/nav_scale.pt was. The views show the free-path cost-to-go
# (env.potential_collision_cost=100: no descent through a wall); training samples among the one-step shield's safe
# moves (ppo.shield) and hands a stacked swarm to the field's descent (ppo.stack_descend), so the network learns
# the gathering; evaluation applies the same two rules and never returns to a state it has seen
# (eval.avoid_revisits). The network never learned to move a stack: run it with eval.stack_descend=true.
# Where a detour can be longer than the 100 steps a collision is priced at (40^3 buildings), evaluate with
# env.potential_collision_cost=1000: D's descent at 100 leads into walls there; at 20^3 both give the same episodes.
defaults:
  - nav_mixed
  - _self_
experiment_name: nav_scale
env:
  potential_collision_cost: 100.0
ppo:
  shield: true
  stack_descend: true
eval:
  shield: true
  stack_descend: true
  avoid_revisits: true
