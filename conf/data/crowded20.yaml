# exp5's crowded maps (paper §4.5): 20^3, 1-38 obstacles of 1-5 voxels; the other keys are the DataConfig defaults
size: [20, 20, 20]
max_obstacles: 38
max_obstacle_size: 5
