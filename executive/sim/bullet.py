"""pybullet, imported once with the build-time line it prints on import silenced.

Every module that simulates takes it from here (``from executive.sim.bullet import pybullet as
p``), so the line never reaches a user's terminal or a JSON on stdout.
"""

from executive.sim import quiet_stdout

with quiet_stdout():
    import pybullet

__all__ = ["pybullet"]
