"""Workers die with their parent: ``kill -9`` of a ``tablesim generate --workers 2`` leaves no worker behind."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"


def children(pid: int) -> set[int]:
    """Pids of the live (not zombie) processes whose parent is ``pid``, from /proc."""
    out = set()
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
        except OSError:
            continue
        state, ppid = stat.rsplit(")", 1)[1].split()[:2]
        if int(ppid) == pid and state != "Z":
            out.add(int(d.name))
    return out


def alive(pid: int) -> bool:
    """Whether ``pid`` is a live process (a zombie counts as dead)."""
    try:
        os.kill(pid, 0)
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (ProcessLookupError, FileNotFoundError):
        return False
    return state != "Z"


def wait_for(predicate, timeout_s: float, step_s: float = 0.2):
    """Poll ``predicate`` until it returns a truthy value or ``timeout_s`` seconds pass; its last value."""
    end = time.monotonic() + timeout_s
    value = predicate()
    while not value and time.monotonic() < end:
        time.sleep(step_s)
        value = predicate()
    return value


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc to find the workers")
def test_killing_the_parent_ends_its_workers(tmp_path):
    env = {**os.environ, "PYTHONPATH": f"{SRC}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    cmd = [sys.executable, "-m", "tablesim.cli", "generate", "--out", str(tmp_path / "ds"), "--num", "400",
           "--workers", "2", "--width", "160", "--height", "120"]
    parent = subprocess.Popen(cmd, env=env, start_new_session=True, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    workers: set[int] = set()
    try:
        workers = wait_for(lambda: children(parent.pid) if len(children(parent.pid)) >= 2 else set(), 120.0)
        assert len(workers) >= 2, f"expected 2 worker processes of the generate run, found {workers}"
        time.sleep(1.0)  # let them import and start working
        workers = children(parent.pid)
        assert len([p for p in workers if alive(p)]) >= 2, "the workers must still be running when the parent dies"
        parent.send_signal(signal.SIGKILL)
        parent.wait(10)
        left = wait_for(lambda: not any(alive(p) for p in workers), 10.0)
        assert left, f"expected no worker alive 10 s after kill -9, found {sorted(filter(alive, workers))}"
    finally:
        for p in {p for p in workers if alive(p)} | children(parent.pid) | {parent.pid}:
            try:
                os.kill(p, signal.SIGKILL)
            except ProcessLookupError:
                pass

