# @package _global_
# flow_blobs with the flow entering through the faces at the far corner t and leaving through those at (0,0,0):
# against the paper's delivery direction (env.flow_inlet=target).
defaults:
  - flow_blobs
  - _self_
experiment_name: flow_blobs_against
env:
  flow_inlet: target
