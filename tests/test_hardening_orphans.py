"""A sweep whose parent process is killed with SIGKILL leaves no process behind: its pool
workers and the multiprocessing resource tracker end with it (a real subprocess, kill -9)."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs /proc (Linux)")

SCRIPT = """
import sys
sys.path.insert(0, {tests!r})
import sweep_sleep_helpers  # noqa: F401  (registers test_sleep)
from mrinav.sweep import run_tasks
specs = [{{"x": i, "pids": {pids!r}, "seconds": 120}} for i in range(4)]
run_tasks("test_sleep", specs, {out!r}, jobs=2, progress=False, log=None)
"""


def _children(pid: int) -> set[int]:
    out = set()
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.add(int(d.name))
    return out


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] not in ("Z", "X")   # a zombie has ended


def test_kill_9_of_a_sweep_leaves_no_process(tmp_path):
    pids = tmp_path / "pids"
    pids.mkdir()
    script = SCRIPT.format(tests=str(Path(__file__).parent), pids=str(pids), out=str(tmp_path / "out"))
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    kids: set[int] = set()
    try:
        deadline = time.monotonic() + 120
        while len(list(pids.glob("*.pid"))) < 2:   # both workers are running a task
            assert proc.poll() is None, "the sweep ended early"
            assert time.monotonic() < deadline, "the workers did not start"
            time.sleep(0.2)
        kids = _children(proc.pid)
        workers = {int(p.stem) for p in pids.glob("*.pid")}
        assert workers <= kids and len(kids) >= 3, (workers, kids)   # two workers and the resource tracker
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        deadline = time.monotonic() + 15
        while any(_alive(p) for p in kids) and time.monotonic() < deadline:
            time.sleep(0.2)
        left = sorted(p for p in kids if _alive(p))
        assert not left, f"processes left behind: {left}"
    finally:
        for p in kids | _children(proc.pid) | {proc.pid}:
            if _alive(p):
                os.kill(p, signal.SIGKILL)
