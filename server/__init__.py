"""Humanoid balance lab: GIWC torque-based balancing on TALOS, served to the browser.

Implements Abi-Farraj, Henze, Ott, Robuffo Giordano & Roa, "Torque-Based Balancing
for a Humanoid Robot Performing High-Force Interaction Tasks", IEEE RA-L 2019.
"""

__version__ = "0.1.0"
