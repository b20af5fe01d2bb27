"""Per-episode metrics computed from the executed trajectory."""
from __future__ import annotations

import numpy as np


def jerk(positions: np.ndarray, dt: float) -> tuple[float, float]:
    """Peak and RMS jerk (units of ``positions`` per s^3) by third finite differences at the control rate.

    positions (T, D): one row per control step (joint positions where a suite has them, else the
    end-effector position). The jerk at each interior point is the norm over D of
    (x[i+3] - 3 x[i+2] + 3 x[i+1] - x[i]) / dt^3. Fewer than 4 samples give NaN.
    """
    x = np.asarray(positions, dtype=np.float64)
    if len(x) < 4:
        return float("nan"), float("nan")
    d3 = (x[3:] - 3 * x[2:-1] + 3 * x[1:-2] - x[:-3]) / dt**3
    mag = np.linalg.norm(d3.reshape(len(d3), -1), axis=1)
    return float(mag.max()), float(np.sqrt(np.mean(mag**2)))
