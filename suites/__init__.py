"""Suites: tasks, gymnasium envs, scripted-expert demos, fixed initial states, outcomes."""
import os as _os

# Rendering is headless: MuJoCo reads MUJOCO_GL when it is first imported, and a suite may be imported
# without the harness (which sets the same default); a value the user set wins.
_os.environ.setdefault("MUJOCO_GL", "egl")
if _os.environ["MUJOCO_GL"] == "osmesa":
    _os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
