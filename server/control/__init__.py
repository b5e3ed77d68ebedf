"""The balance controller: wrench-distribution QP (eq. 4-6), CoM law (eq. 15),
interaction compliances, torques (eq. 7), contact switching (Algorithm 1).

``config`` (modes, gains) and ``diagnostics`` (what a tick reports) need neither
Pinocchio nor piqp: the view and the API import them.
"""
