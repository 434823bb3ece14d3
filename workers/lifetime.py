"""Child processes that never outlive their parent.

A worker started by ``grn run`` or ``grn worker --jobs N`` asks the kernel (Linux ``prctl(PR_SET_PDEATHSIG)``)
to send it SIGTERM when its parent dies, so that even a parent killed with SIGKILL leaves no orphan
evaluating batches for nobody. Elsewhere this is a no-op; the parent still terminates its children itself.
"""
from __future__ import annotations

import ctypes
import os
import signal
import sys

_PR_SET_PDEATHSIG = 1


def die_with_parent(parent_pid: int | None = None) -> None:
    """Have this process receive SIGTERM when its parent exits. Call it first thing in the child; if the parent
    (``parent_pid``, when known) is already gone, exit at once."""
    if not sys.platform.startswith("linux"):
        return
    try:
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
    except (OSError, AttributeError):
        return
    if parent_pid is not None and os.getppid() != parent_pid:
        os._exit(0)   # the parent died before prctl took effect
