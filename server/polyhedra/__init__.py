"""Polyhedral cones and polytopes of wrenches: V/H-representations, Minkowski sums,
LPs. Pure numpy/scipy/cdd.
"""
