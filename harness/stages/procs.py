"""Worker processes: spawned (never forked: MuJoCo's GL contexts do not survive a fork), and tied to
their parent, so that killing a sweep or an evaluation never leaves orphaned workers training or
stepping in the background."""
from __future__ import annotations

import os
import signal
import sys


def die_with_parent() -> None:
    """Ask the kernel to send this process SIGTERM when its parent dies (Linux prctl
    PR_SET_PDEATHSIG; a no-op elsewhere), and exit at once if the parent is already gone."""
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG = 1
        except (OSError, AttributeError):
            return
    if os.getppid() == 1:
        os._exit(1)


def init_worker(fn=None, *args) -> None:
    """A pool initializer: ``die_with_parent`` and then ``fn(*args)`` when given."""
    die_with_parent()
    if fn is not None:
        fn(*args)
