"""VQActFlow benchmark harness: config, registry, trainer, evaluator, run store, tables, CLI."""
import os as _os

# Rendering is headless. MuJoCo reads MUJOCO_GL when it is first imported, so the harness sets it
# before any suite imports a simulator; a value the user set wins.
_os.environ.setdefault("MUJOCO_GL", "egl")
if _os.environ["MUJOCO_GL"] == "osmesa":
    _os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
# Hub-backed libraries (transformers) must never wait on a network that is not there.
_os.environ.setdefault("HF_HUB_OFFLINE", "1")
_os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")

__version__ = "0.1.0"
