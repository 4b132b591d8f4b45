# @package _global_
# flow_vessels on 20^3 blob fields (the paper's 20^3 maps: up to 60 blobs of <= 4 voxels), the flow entering
# through the three faces at (0,0,0) (with the delivery direction of the corner); flow_blobs_against reverses it.
defaults:
  - flow_vessels
  - _self_
experiment_name: flow_blobs
data:
  generator: blobs
