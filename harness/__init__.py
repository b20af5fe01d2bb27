"""VQActFlow benchmark harness, grouped by the data flow (each layer imports only the ones before it):

    protocol/   config, registry, run store, statistics
    stages/     demos and samples, tokenizer, trainer, stage runner (pipeline), evaluator, ceilings, recordings
    scale/      sweeps, reproduction plans and estimates, local and Ray backends, repro check, latency bench
    analysis/   tables, paper tables and figures, claims, comparisons and power plans, report, runs
    cli.py      the ``harness`` command line (with cliargs.py and base_errors.py)
"""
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
