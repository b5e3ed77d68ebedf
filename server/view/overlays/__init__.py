"""What the 3-D view draws over the robot: CoM, ZMPs, support areas, GIWC slices,
forces, the floor map.
"""
