"""Worker processes that exit when their parent dies (the initializer of every process pool tablesim starts).

A ``ProcessPoolExecutor`` worker blocks on its call queue; when the parent is killed (``kill -9``, the OOM
killer) nothing wakes it, so it would live on forever holding its memory and GL context. :func:`exit_with_parent`
makes the worker die with the parent: on Linux the kernel sends it SIGKILL (``prctl(PR_SET_PDEATHSIG)``), and
everywhere a daemon thread polls ``os.getppid()`` and ends the process once the parent is gone. Files are
written atomically, so a killed worker leaves no half-written file (``tablesim generate --resume`` continues).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import signal
import sys
import threading
import time

__all__ = ["PARENT_POLL_S", "exit_with_parent", "parent_death_signal"]

PARENT_POLL_S = 1.0  # seconds between the watchdog's looks at the parent pid
PR_SET_PDEATHSIG = 1  # linux/prctl.h


def exit_with_parent(parent_pid: int | None = None, poll_s: float = PARENT_POLL_S) -> None:
    """Make this process exit when its parent (pid ``parent_pid``; default: the current parent) dies: the
    Linux parent-death signal where available, and a watchdog thread polling every ``poll_s`` seconds."""
    parent = os.getppid() if parent_pid is None else int(parent_pid)
    parent_death_signal(signal.SIGKILL)
    if os.getppid() != parent:  # the parent died before the signal was armed
        os._exit(1)
    thread = threading.Thread(target=_watch_parent, args=(parent, poll_s), name="exit-with-parent", daemon=True)
    thread.start()


def parent_death_signal(sig: int) -> bool:
    """Ask the Linux kernel to send ``sig`` to this process when its parent thread dies; False elsewhere or
    when prctl is unavailable."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        return libc.prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _watch_parent(parent: int, poll_s: float) -> None:
    """Poll every ``poll_s`` seconds; end the process (exit status 1) once the parent pid is no longer ours."""
    while os.getppid() == parent:
        time.sleep(poll_s)
    os._exit(1)
