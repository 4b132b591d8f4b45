# exp5's crowded maps (paper §4.5): 10^3, 1-15 obstacles of 1-4 voxels; the other keys are the DataConfig defaults
size: [10, 10, 10]
max_obstacles: 15
max_obstacle_size: 4
