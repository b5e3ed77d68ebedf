"""Wiring and entry points: the lab (simulation + view + API), the command line,
headless scenario runs.
"""
