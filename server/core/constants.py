"""Physical constants shared by the analyses.

The controller does not use these: it takes gravity from the robot model
(:attr:`server.robot.dynamics.RobotDynamics.gravity_acceleration`). They are the
default of the stability functions when they analyse a stance that no simulation
stands on (the analysis API, the teaching views, the tests).
"""

STANDARD_GRAVITY = 9.81
"""g [m/s²] of the analyses (the scene's MuJoCo gravity is the same value): gravity
is g0 = (0, 0, −g) in the world, z up."""
