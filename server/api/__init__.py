"""The JSON API (FastAPI): routes, request bodies, the equilibrium analysis. Reads the
simulation only through its handle.
"""
