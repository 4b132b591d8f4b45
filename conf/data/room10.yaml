# exp1's maps (paper §4.1): 10^3, 1-8 obstacles of 1-3 voxels; the other keys are the DataConfig defaults
size: [10, 10, 10]
max_obstacles: 8
max_obstacle_size: 3
