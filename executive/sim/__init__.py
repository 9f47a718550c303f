"""The pybullet world: objects, the person, the platform."""

import contextlib
import io

with contextlib.redirect_stdout(io.StringIO()):  # pybullet prints its build time on import
    import pybullet  # noqa: F401
