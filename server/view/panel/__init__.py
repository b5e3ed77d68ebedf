"""The control panel of the 3-D view: status, controls, forces, scenarios and contact
switches, the lecture token gate.
"""
