# exp2's maps (paper §4.2): 20^3, 1-15 obstacles of 1-4 voxels; the other keys are the DataConfig defaults
size: [20, 20, 20]
max_obstacles: 15
max_obstacle_size: 4
