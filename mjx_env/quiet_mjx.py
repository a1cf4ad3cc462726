"""`mujoco.mjx`, imported without the note it prints when its optional warp
backend is absent, so the CLI's output stays clean. The MJX drives import
it from here; nothing on a planar run's path does (mujoco.mjx with trimesh
is 0.7 s of a command's start on 2 CPU cores)."""
import contextlib
import io

with contextlib.redirect_stdout(io.StringIO()):
  from mujoco import mjx  # noqa: F401

__all__ = ["mjx"]
