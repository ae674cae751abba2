"""A task kind for tests/test_hardening_orphans.py only: ``test_sleep`` writes its worker's
pid into ``spec["pids"]`` and sleeps ``spec["seconds"]``."""

from __future__ import annotations

import os
import time
from pathlib import Path

from mrinav.config import ConfigError
from mrinav.sweep.registry import register_task_kind


def validate_sleep(spec: dict) -> dict:
    if set(spec) != {"x", "pids", "seconds"}:
        raise ConfigError("test_sleep: keys x, pids, seconds")
    return dict(spec)


def run_sleep(spec: dict, seed, task_dir) -> dict:
    (Path(spec["pids"]) / f"{os.getpid()}.pid").write_text(str(os.getpid()))
    time.sleep(float(spec["seconds"]))
    return {"x": spec["x"]}


register_task_kind("test_sleep", run_sleep, validate_sleep, uses_seed=False,
                   description="tests only: record the worker pid and sleep")
