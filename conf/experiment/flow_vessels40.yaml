# @package _global_
# flow_vessels on 40^3 vessel networks, 400 steps: the size where planners run out of time per decision
# (issue 44's 50 ms budget).
defaults:
  - flow_vessels
  - _self_
experiment_name: flow_vessels40
data:
  size: [40, 40, 40]
env:
  max_steps: 400
