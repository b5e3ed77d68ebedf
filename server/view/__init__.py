"""The browser view (viser): robot and scene, pose streaming, drag-to-push, plots,
overlays and the control panel. Reads the simulation only through its handle.
"""
