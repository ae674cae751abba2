"""Suite set-up: with pytest-xdist workers, warm numba's disk cache once, in parallel, first.

With an empty numba cache (a fresh clone, as in CI) every xdist worker would compile the
same costly kernels side by side. Before the workers start, the controlling process runs
the groups of ``tests/warm_kernels.py`` in one process each (as many as workers, at most the
number of groups), so each of those kernels is compiled once; the workers then load them from
the cache. With a warm cache the groups only load (a few seconds). Skipped without ``-n``,
and with ``MRINAV_TEST_WARM=0``. A group that fails is reported and the suite goes on (its
tests compile and fail as they would have).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest


def _workers(config) -> int:
    n = getattr(config.option, "numprocesses", None)
    if n in (None, 0):
        return 0
    if isinstance(n, str):          # "auto" / "logical"
        return os.cpu_count() or 1
    return int(n)


@pytest.hookimpl(tryfirst=True)          # before pytest-xdist starts its workers (trylast)
def pytest_sessionstart(session):
    config = session.config
    if hasattr(config, "workerinput") or os.environ.get("MRINAV_TEST_WARM", "1") == "0":
        return
    n = _workers(config)
    if n < 2:
        return
    here = Path(__file__).with_name("warm_kernels.py")
    sys.path.insert(0, str(here.parent))
    try:
        from warm_kernels import GROUPS
    finally:
        sys.path.pop(0)
    groups = list(GROUPS)
    per = [groups[i::n] for i in range(min(n, len(groups)))]
    t0 = time.perf_counter()
    procs = [subprocess.Popen([sys.executable, str(here), *g], stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True) for g in per]
    lines = []
    for g, p in zip(per, procs):
        out, _ = p.communicate()
        if p.returncode:
            lines.append(f"warm-up group {' '.join(g)} failed (exit {p.returncode}); its tests compile "
                         f"as usual:\n{out[-2000:]}")
        else:
            lines.extend(out.strip().splitlines())
    lines.append(f"numba cache warm-up: {time.perf_counter() - t0:.0f} s in {len(per)} processes")
    tr = config.pluginmanager.get_plugin("terminalreporter")
    for line in lines:
        tr.write_line(line) if tr is not None else sys.stderr.write(line + "\n")
