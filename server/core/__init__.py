"""Shared ground: errors, paths, typing and small spatial helpers. Imports nothing of
the lab.
"""
