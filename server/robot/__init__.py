"""The robot: configuration, the MuJoCo scene and Pinocchio model, the state map
between them, per-tick dynamics, and the scene geometry the view draws.
"""
