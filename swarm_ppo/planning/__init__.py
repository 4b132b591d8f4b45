"""Planners over voxel grids: single-particle search (A*, Dijkstra, JPS), the cost-to-go field, the exact joint-
state oracle and the gathering plans."""
