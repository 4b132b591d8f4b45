# @package _global_
# The shipped experiments/models/flow_track.pt (issue 44, experiments/flow.md): flow_vessels' maps, swarm, targets
# and randomised drift, learned by imitation of the drift-aware tracker (imitate.teacher=drift_track: 400 of its
# episodes, one DAgger round of 200 policy episodes, unshielded as the tracker runs) and evaluated as its teacher
# runs, with no decision-time rule: the one-step shield forbids the dive through the rock that the tracker's dose
# takes (0.50 delivered with no drift under flow_vessels' rules, against 1.00 without them).
#   python -m swarm_ppo.imitate experiment=flow_vessels_track seed=0 torch_threads=1
defaults:
  - flow_vessels
  - _self_
experiment_name: flow_vessels_track
imitate:
  teacher: drift_track
  episodes: 400
  dagger_rounds: 1
  dagger_episodes: 200
  shield: false
eval:
  shield: false
  stack_descend: false
  avoid_revisits: false
