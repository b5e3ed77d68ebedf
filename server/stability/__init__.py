"""Wrench algebra and the ZMP, the contact model (eq. 6), the GIWC (eq. 8), the
balance potential H (eq. 11-16), equilibrium LPs and support areas. Pure math: no
MuJoCo, Pinocchio, viser or FastAPI.
"""
