"""The simulation: the 1 kHz loop and its parts, its handle (the one interface the view
and the API use), its values and commands, and the child process that runs it.
"""
