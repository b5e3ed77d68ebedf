"""Shared ground: errors, paths, array types, physical constants and the lecture
token. Imports nothing else of the lab.
"""
