"""The sweep engine: run many tasks of one kind, locally or on a Dask cluster, with resume.

:func:`run_tasks` is the Python API (``mrinav sweep`` and benchmarks call it)::

    rows = run_tasks("navigate", [{"scenario": "phantom", "policy": p, "seed": s}
                                  for p in ("zero", "push") for s in range(32)], "out/nav")

Steps:

1. every specification is validated and resolved by its kind (:mod:`mrinav.sweep.registry`)
   before anything is written or started: a bad one raises
   :class:`mrinav.config.ConfigError` (one line naming the task, the field and the allowed
   values);
2. each task is identified by a hash of the mrinav version, its kind (name and version) and
   its resolved specification (``task_id``, 16 hex digits: :func:`task_hash`); its result
   lives in ``DIR/tasks/<task_id>/result.json``, next to any files the kind writes;
3. tasks whose ``result.json`` exists are skipped (resume after a crash or Ctrl-C); with
   ``retry_errors=True`` tasks recorded as errors run again;
4. the rest run on a runner: ``serial`` (this process), ``pool`` (the default: a local
   ``concurrent.futures.ProcessPoolExecutor`` with the ``spawn`` start method, one
   process per core) or ``dask`` (a local Dask cluster of ``workers`` processes, or the
   cluster at ``scheduler``, or a ``distributed.Client`` given by the caller). Every worker
   is pinned to one numba / OpenMP / OpenBLAS / MKL / torch thread, and a pool worker ends
   with its parent, also when the parent is killed with SIGKILL (:func:`die_with_parent`);
5. all rows are gathered into ``DIR/results.json`` (full nested rows), ``DIR/results.csv``
   and, with pyarrow installed, ``DIR/results.parquet`` (:mod:`mrinav.sweep.table`).

Atomicity: a task runs in a fresh hidden folder ``DIR/tasks/.<task_id>.part-<host>-<pid>-…``
and ends by writing ``result.json`` into it and renaming the folder to
``DIR/tasks/<task_id>`` (one atomic rename), so a task folder is either complete or absent.
A worker killed mid-task leaves only a hidden ``.part`` folder, which a later run on the same
host removes once its process is gone. Worker deaths are retried: the pool restarts its
workers and runs the task again (alone, if several were running when the worker died, so
that the task that kills its process is found); after :data:`MAX_DEATHS` deaths the task is
recorded as an error. Dask retries a task whose worker died by itself (the scheduler's
``allowed-failures``, 3 by default), then it is recorded as an error.

Determinism: a task is a pure function of its resolved specification and seed, so serial,
pool and Dask runs give the same results (bitwise, for deterministic kinds; the tests check
it). Seeds come from the specification (``seed``) or from :func:`derive_seed`.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import multiprocessing
import multiprocessing.context
import os
import shutil
import socket
import sys
import time
import traceback
import uuid
from collections import Counter, deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from mrinav.config import ConfigError
from mrinav.io import _default, atomic_write_json
from mrinav.sweep.registry import TaskKind, get_kind, spec_base_dir
from mrinav.sweep.provenance import environment

__all__ = ["Task", "Results", "run_tasks", "run_sweep", "prepare_tasks", "execute_task", "task_hash", "derive_seed",
           "canonical", "package_version", "pin_threads", "PIN_ENV", "MAX_DEATHS", "TASKS", "RESULT"]

#: Thread limits every worker gets (set in the environment of spawned workers, and applied
#: at run time to numba and torch in each worker).
PIN_ENV = {"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
           "MKL_NUM_THREADS": "1"}
#: A task whose pool worker died this many times is recorded as an error.
MAX_DEATHS = 3
#: Subfolder of the output folder holding one folder per task.
TASKS = "tasks"
#: The file that marks a finished task (its row).
RESULT = "result.json"
#: Largest number of tasks one call accepts.
MAX_TASKS = 1_000_000


# ---------------------------------------------------------------------------------------
# Tasks
# ---------------------------------------------------------------------------------------


def canonical(obj: Any) -> Any:
    """``obj`` as plain JSON data (NumPy scalars and arrays, tuples and paths converted)."""
    return json.loads(json.dumps(obj, default=_default))


def package_version() -> str:
    """The installed mrinav version (``mrinav.__version__``), part of every task's hash."""
    import mrinav

    return str(mrinav.__version__)


def task_hash(kind: TaskKind, resolved: Mapping, version: str | None = None) -> str:
    """SHA-256 (hex) of the mrinav version, the kind's name and version and the resolved
    specification.

    ``version``: the mrinav version to hash (default: :func:`package_version`). With it in
    the hash, an upgrade of mrinav names every task anew, so results computed by an older
    version in the same output folder are not reused (they stay on disk, unused); a
    kind's own ``version`` does the same for a change of one kind between releases.
    """
    text = json.dumps({"mrinav": package_version() if version is None else str(version), "kind": kind.name,
                       "version": kind.version, "spec": resolved},
                      sort_keys=True, separators=(",", ":"), default=_default)
    return hashlib.sha256(text.encode()).hexdigest()


def derive_seed(digest: str) -> int:
    """A seed in [0, 2³²) from a task hash: ``SeedSequence(int(digest, 16))``'s first word."""
    return int(np.random.SeedSequence(int(digest, 16)).generate_state(1, dtype=np.uint32)[0])


@dataclass(frozen=True)
class Task:
    """One resolved task: identity, specification, seed and the grid values that made it."""

    task_id: str
    kind: str
    spec: dict
    seed: int | None
    params: dict = field(default_factory=dict)
    kind_version: int = 1
    mrinav_version: str | None = None
    """The mrinav version in the task's hash (the version that validated it)."""

    def payload(self) -> dict:
        return {"task_id": self.task_id, "kind": self.kind, "kind_version": self.kind_version,
                "mrinav_version": self.mrinav_version, "spec": self.spec, "seed": self.seed,
                "params": self.params}


def _describe(params: Mapping, index: int, n: int) -> str:
    if params:
        vals = ", ".join(f"{k}={v!r}" for k, v in params.items())
        if len(vals) > 160:
            vals = vals[:157] + "..."
        return f"task {index + 1} of {n} ({vals})"
    return f"task {index + 1} of {n}"


def prepare_tasks(kind: str, specs: Sequence[Mapping], params: Sequence[Mapping] | None = None,
                  base_dir: str | Path | None = None) -> list[Task]:
    """Validate and resolve every specification; one :class:`Task` per distinct task.

    ``params``: per specification, the grid values that made it (recorded in the table);
    ``base_dir``: the folder relative paths in the specifications are taken from (the
    sweep file's folder; default: the current folder). Tasks whose resolved specifications
    are equal are merged (the first one's params are kept).

    Raises :class:`ConfigError` (one line, naming the task and the field) for any invalid
    specification, before anything runs.
    """
    k = get_kind(kind)
    specs = list(specs)
    if not specs:
        raise ConfigError("no tasks: the sweep is empty")
    if len(specs) > MAX_TASKS:
        raise ConfigError(f"{len(specs)} tasks: allowed at most {MAX_TASKS}")
    params = list(params) if params is not None else [{} for _ in specs]
    if len(params) != len(specs):
        raise ValueError("params must have one entry per specification")
    tasks: dict[str, Task] = {}
    version = package_version()
    with spec_base_dir(base_dir):
        for i, (spec, par) in enumerate(zip(specs, params)):
            if not isinstance(spec, Mapping):
                raise ConfigError(f"{_describe(par, i, len(specs))}: a specification must be a table "
                                  f"of fields, not {type(spec).__name__}")
            try:
                resolved = k.validate(dict(spec))
                resolved = canonical(resolved)
            except ConfigError as err:
                raise ConfigError(f"{_describe(par, i, len(specs))}: {err}") from None
            except TypeError as err:
                raise ConfigError(f"{_describe(par, i, len(specs))}: resolved specification is not "
                                  f"JSON data ({err})") from None
            if not isinstance(resolved, dict):
                raise TypeError(f"validate_fn of kind {kind!r} returned {type(resolved).__name__}, not a dict")
            digest = task_hash(k, resolved, version)
            tid = digest[:16]
            if tid in tasks:
                continue
            seed = resolved.get("seed")
            if seed is None:
                seed = derive_seed(digest) if k.uses_seed else None
            elif isinstance(seed, bool) or not isinstance(seed, int):
                raise ConfigError(f"{_describe(par, i, len(specs))}: seed = {seed!r}: allowed an integer ≥ 0")
            tasks[tid] = Task(tid, k.name, resolved, seed, canonical(dict(par)), k.version, version)
    return list(tasks.values())


# ---------------------------------------------------------------------------------------
# One task in a worker
# ---------------------------------------------------------------------------------------


def pin_threads() -> dict:
    """Limit this process to one numba / BLAS / torch thread; returns the previous settings.

    Sets :data:`PIN_ENV` in ``os.environ`` only where numba is not imported yet (numba
    refuses a changed ``NUMBA_NUM_THREADS`` once its threads run), and calls
    ``numba.set_num_threads(1)`` and ``torch.set_num_threads(1)`` for the libraries already
    imported.
    """
    prev: dict = {}
    for key, val in PIN_ENV.items():
        if key == "NUMBA_NUM_THREADS" and "numba" in sys.modules:
            continue
        os.environ.setdefault(key, val)
    if "numba" in sys.modules:
        import numba

        prev["numba"] = numba.get_num_threads()
        numba.set_num_threads(1)
    if "torch" in sys.modules:
        torch = sys.modules["torch"]
        prev["torch"] = torch.get_num_threads()
        torch.set_num_threads(1)
    return prev


def _restore_threads(prev: Mapping) -> None:
    if "numba" in prev:
        import numba

        numba.set_num_threads(prev["numba"])
    if "torch" in prev:
        sys.modules["torch"].set_num_threads(prev["torch"])


def _read_row(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (FileNotFoundError, NotADirectoryError):
        return None
    except (json.JSONDecodeError, UnicodeDecodeError):
        return None   # not ours (the engine writes atomically); treated as missing


def _part_dir(tasks_dir: Path, task_id: str) -> Path:
    host = socket.gethostname().replace("-", "_") or "host"
    return tasks_dir / f".{task_id}.part-{host}-{os.getpid()}-{uuid.uuid4().hex[:8]}"


def _commit(part: Path, final: Path) -> bool:
    """Rename the finished ``part`` folder onto ``final``; False if another run was first."""
    try:
        os.rename(part, final)
        return True
    except OSError:
        if (final / RESULT).exists():
            shutil.rmtree(part, ignore_errors=True)
            return False
        shutil.rmtree(final, ignore_errors=True)   # a folder without result.json is not a result
        os.rename(part, final)
        return True


def _error_info(err: BaseException) -> dict:
    return {"type": type(err).__name__, "message": str(err).splitlines()[0][:500] if str(err) else "",
            "traceback": "".join(traceback.format_exception(type(err), err, err.__traceback__))[-8000:]}


def _row(payload: Mapping, status: str, result: Any, error: Any, prov: dict) -> dict:
    return {"task_id": payload["task_id"], "kind": payload["kind"],
            "kind_version": payload.get("kind_version", 1), "mrinav_version": payload.get("mrinav_version"),
            "status": status,
            "params": payload.get("params", {}), "seed": payload["seed"], "result": result,
            "error": error, "spec": payload["spec"], "provenance": prov}


def execute_task(payload: Mapping, run_fn: Callable, out_dir: str, runner: str = "pool",
                 pin: bool = True) -> dict:
    """Run one task (in a worker) and write its row atomically; returns the row.

    ``payload``: :meth:`Task.payload`; ``run_fn``: the kind's run function; ``out_dir``: the
    sweep's output folder (shared by all workers); ``runner``: recorded in the provenance.
    If the task's folder already holds a result, that row is returned without running.
    """
    if pin:
        pin_threads()
    tasks_dir = Path(out_dir) / TASKS
    final = tasks_dir / payload["task_id"]
    existing = _read_row(final / RESULT)
    if existing is not None and existing.get("status") == "ok":
        return existing
    part = _part_dir(tasks_dir, payload["task_id"])
    part.mkdir(parents=True)
    committed = False
    try:
        started = time.time()
        t0 = time.perf_counter()
        try:
            result = run_fn(payload["spec"], payload["seed"], part)
            try:
                result = canonical(result)
            except (TypeError, ValueError) as err:
                raise TypeError(f"the result of kind {payload['kind']!r} is not JSON data: {err}") from None
            if not isinstance(result, dict):
                raise TypeError(f"kind {payload['kind']!r} returned {type(result).__name__}, not a dict")
            status, error = "ok", None
        except Exception as err:   # recorded, not raised: one failing task does not stop a sweep
            status, result, error = "error", None, _error_info(err)
        wall = time.perf_counter() - t0
        prov = {**environment(), "host": socket.gethostname(), "pid": os.getpid(), "runner": runner,
                "started_at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(started)),
                "started_unix": started, "wall_s": wall}
        row = _row(payload, status, result, error, prov)
        atomic_write_json(part / RESULT, row)
        committed = _commit(part, final)
        if not committed:
            other = _read_row(final / RESULT)
            if other is not None:
                return other
        return row
    finally:
        if not committed and part.exists():
            shutil.rmtree(part, ignore_errors=True)


def _record_failure(out: Path, task: Task, error: dict, runner: str) -> dict:
    """Write an error row for a task whose worker died (from the parent process)."""
    tasks_dir = out / TASKS
    part = _part_dir(tasks_dir, task.task_id)
    part.mkdir(parents=True)
    prov = {**environment(), "host": socket.gethostname(), "pid": os.getpid(), "runner": runner,
            "started_at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "wall_s": None}
    row = _row(task.payload(), "error", None, error, prov)
    atomic_write_json(part / RESULT, row)
    if not _commit(part, tasks_dir / task.task_id):
        return _read_row(tasks_dir / task.task_id / RESULT) or row
    return row


def clean_stale_parts(out: str | Path) -> int:
    """Remove ``.part`` folders left by dead processes of this host; returns how many."""
    tasks_dir = Path(out) / TASKS
    if not tasks_dir.is_dir():
        return 0
    host = socket.gethostname().replace("-", "_") or "host"
    n = 0
    for p in tasks_dir.glob(".*.part-*"):
        try:
            _, rest = p.name.split(".part-", 1)
            h, pid, _ = rest.rsplit("-", 2)
            pid = int(pid)
        except ValueError:
            continue
        if h != host or _alive(pid):
            continue
        shutil.rmtree(p, ignore_errors=True)
        n += 1
    return n


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


# ---------------------------------------------------------------------------------------
# Runners
# ---------------------------------------------------------------------------------------


@contextlib.contextmanager
def _environ(values: Mapping[str, str]):
    old = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


class _PinnedProcess(multiprocessing.context.SpawnProcess):
    """A spawned process whose environment has :data:`PIN_ENV` from its first instruction
    (set around ``start`` only: the parent's numba may refuse a changed thread count)."""

    def start(self):
        with _environ(PIN_ENV):
            super().start()


class _PinnedSpawnContext(multiprocessing.context.SpawnContext):
    Process = _PinnedProcess


def _worker_init(parent_pid: int | None = None) -> None:
    die_with_parent(parent_pid)
    pin_threads()


#: ``prctl`` option: the signal the kernel sends this process when its parent exits (Linux).
PR_SET_PDEATHSIG = 1


def die_with_parent(parent_pid: int | None = None) -> None:
    """Make this (worker) process end when its parent does, even if the parent is killed
    with SIGKILL and runs no clean-up: on Linux ``prctl(PR_SET_PDEATHSIG, SIGKILL)`` (through
    ctypes), elsewhere a daemon thread that polls the parent pid every 0.5 s. If the parent
    has already gone (``os.getppid() != parent_pid``), exit now. Once the workers are gone the
    multiprocessing resource tracker, which reads until its last writer closes, ends too."""
    import signal

    armed = False
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            armed = libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
        except (OSError, AttributeError):
            armed = False
    if parent_pid is not None and os.getppid() != parent_pid:
        os._exit(1)   # the parent died before the signal was armed
    if not armed and parent_pid is not None:
        import threading

        def watch() -> None:
            while os.getppid() == parent_pid:
                time.sleep(0.5)
            os._exit(1)

        threading.Thread(target=watch, name="mrinav-parent-watch", daemon=True).start()


def default_jobs() -> int:
    """Processes of the default pool: the CPUs this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:   # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def _run_serial(tasks, kind, out, on_row):
    prev = pin_threads()
    try:
        for t in tasks:
            on_row(execute_task(t.payload(), kind.run, str(out), "serial", pin=False))
    finally:
        _restore_threads(prev)


def _run_pool(tasks, kind, out, jobs, on_row, log):
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    ctx = _PinnedSpawnContext()
    pending = deque(tasks)
    deaths: Counter = Counter()
    suspects: set[str] = set()
    ex = None
    inflight: dict = {}
    try:
        while pending or inflight:
            if ex is None:
                ex = ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=_worker_init,
                                         initargs=(os.getpid(),))
            broken = False
            # a suspect (running when a worker died) runs alone, so a death names its task
            while pending and len(inflight) < jobs and not any(t.task_id in suspects for t in inflight.values()):
                t = pending[0]
                if t.task_id in suspects and inflight:
                    break
                try:
                    f = ex.submit(execute_task, t.payload(), kind.run, str(out), "pool")
                except BrokenProcessPool:
                    broken = True
                    break
                pending.popleft()
                inflight[f] = t
            if not broken and inflight:
                done, _ = wait(list(inflight), return_when=FIRST_COMPLETED)
            else:
                done = set()
            died = []
            for f in done:
                try:
                    row = f.result()
                except BrokenProcessPool:
                    broken = True
                    died.append(inflight.pop(f))
                else:
                    t = inflight.pop(f)
                    suspects.discard(t.task_id)
                    on_row(row)
            if broken:
                ex.shutdown(wait=True, cancel_futures=True)
                ex = None
                for f, t in list(inflight.items()):   # every future of a broken pool is done now
                    inflight.pop(f)
                    exc = f.exception() if f.done() and not f.cancelled() else BrokenProcessPool("cancelled")
                    if exc is None:
                        suspects.discard(t.task_id)
                        on_row(f.result())
                    else:
                        died.append(t)
                clean_stale_parts(out)
                if len(died) == 1:
                    t = died[0]
                    deaths[t.task_id] += 1
                    suspects.discard(t.task_id)
                    if deaths[t.task_id] >= MAX_DEATHS:
                        on_row(_record_failure(out, t, {
                            "type": "WorkerDied", "message": f"the worker process died {deaths[t.task_id]} "
                            "times while running this task (killed, out of memory or crashed)",
                            "traceback": ""}, "pool"))
                        continue
                else:
                    suspects.update(t.task_id for t in died)
                log(f"a worker process died; restarting the pool and retrying {len(died)} task(s)")
                for t in reversed(died):
                    pending.appendleft(t)
    except BaseException:
        if ex is not None:
            procs = list(getattr(ex, "_processes", {}).values())
            ex.shutdown(wait=False, cancel_futures=True)
            for p in procs:
                with contextlib.suppress(Exception):
                    p.terminate()
            for p in procs:
                with contextlib.suppress(Exception):
                    p.join(5)
            ex = None
        raise
    finally:
        if ex is not None:
            ex.shutdown(wait=True)


def _connect_dask(workers=None, scheduler=None, client=None, log=None):
    """``(client, owned)``: the given client, one connected to ``scheduler``, or a new local
    cluster of ``workers`` processes; ``owned``: what the caller closes afterwards."""
    try:
        import distributed
    except ImportError:
        raise ConfigError("--workers/--scheduler need Dask: pip install 'mrinav[sweep]' "
                          "(dask[distributed])") from None
    owned: list = []
    if client is None:
        if scheduler is not None:
            try:
                client = distributed.Client(scheduler, timeout="20s")
            except (OSError, TimeoutError, ValueError) as err:
                raise ConfigError(f"scheduler = {scheduler!r}: cannot connect ({err})") from None
            owned.append(client)
        else:
            cluster = distributed.LocalCluster(n_workers=int(workers), threads_per_worker=1, processes=True,
                                               env=dict(PIN_ENV))
            client = distributed.Client(cluster)
            owned.extend([client, cluster])
    if log:
        n_workers = len(client.scheduler_info().get("workers", {}))
        log(f"dask: {n_workers} workers at {client.scheduler.address}; dashboard {client.dashboard_link}")
    return client, owned


def _run_dask(tasks, kind, out, on_row, client):
    import distributed
    from distributed import as_completed

    token = uuid.uuid4().hex[:8]
    futures = {}
    for t in tasks:
        f = client.submit(execute_task, t.payload(), kind.run, str(out), "dask",
                          key=f"mrinav-{t.kind}-{t.task_id}-{token}", pure=False)
        futures[f] = t
    try:
        for f in as_completed(futures):
            t = futures[f]
            try:
                row = f.result()
            except distributed.KilledWorker as err:
                row = _record_failure(out, t, {"type": "WorkerDied", "message": f"the Dask worker running this "
                                               f"task died repeatedly ({err})", "traceback": ""}, "dask")
            on_row(row)
    except BaseException:
        client.cancel(list(futures))
        raise


# ---------------------------------------------------------------------------------------
# The API
# ---------------------------------------------------------------------------------------


class Results(list):
    """The rows of a sweep (a list, in task order), with counts and the files written."""

    n_skipped: int = 0
    n_run: int = 0
    files: list

    @property
    def n_errors(self) -> int:
        return sum(1 for r in self if r.get("status") != "ok")


def _log_stderr(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def run_tasks(kind: str, specs: Iterable[Mapping], out_dir: str | Path, *,
              params: Sequence[Mapping] | None = None, jobs: int | None = None, serial: bool = False,
              workers: int | None = None, scheduler: str | None = None, client: Any = None,
              retry_errors: bool = False, progress: bool | None = None, table: str | None = "results",
              base_dir: str | Path | None = None, log: Callable[[str], None] | None = _log_stderr,
              metadata: Mapping | None = None, overwrite: bool = False) -> Results:
    """Run tasks of ``kind`` (one per specification) into ``out_dir``; returns their rows.

    Parameters
    ----------
    kind : str
        A registered task kind (:func:`mrinav.sweep.registry.kind_names`).
    specs : iterable of dict
        One specification per task, as the kind's ``validate_fn`` accepts it.
    out_dir : path
        Output folder (``tasks/<task_id>/`` per task, and the tables). With Dask, a folder
        every worker can write (a shared file system).
    params : list of dict, optional
        The grid values of each specification (table columns ``params.*``).
    jobs : int, optional
        Processes of the local pool (default: the usable CPUs).
    serial : bool
        Run in this process, one task after the other.
    workers : int, optional
        Start a local Dask cluster of this many single-threaded worker processes.
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://HOST:PORT``).
    client : distributed.Client, optional
        An existing Dask client (e.g. of a dask-jobqueue cluster); not closed here.
    retry_errors : bool
        Run again tasks recorded as errors (otherwise they count as finished).
    progress : bool or None
        tqdm bar over tasks; None: only on a terminal.
    table : str or None
        Stem of the gathered tables in ``out_dir`` (None: no tables).
    base_dir : path, optional
        Folder that relative paths in the specifications are taken from.
    log : callable or None
        Receives one-line messages (default: standard error).
    metadata : dict, optional
        Written to ``out_dir/<table>.meta.json`` with the task list (the sweep's name, spec).
    overwrite : bool
        ``out_dir`` may hold another sweep (or another command's run): its files are removed
        before the first task starts. Otherwise such a folder is refused; the same sweep's
        folder is resumed.

    Returns
    -------
    Results — a list of rows (dicts: task_id, kind, status ``ok``/``error``, params, seed,
    result, error, spec, provenance), in the order of ``specs`` (merged duplicates once).

    Raises
    ------
    ConfigError
        An invalid specification or runner option, an output path that is a file, or an
        output folder holding another sweep or run (without ``overwrite``), before any task
        starts or any file is written.
    """
    log = log or (lambda msg: None)
    chosen = [name for name, on in (("serial", serial), ("jobs", jobs is not None), ("workers", workers is not None),
                                    ("scheduler", scheduler is not None), ("client", client is not None)) if on]
    if len(chosen) > 1:
        raise ConfigError(f"choose one runner: {' and '.join(chosen)} given")
    for name, val in (("jobs", jobs), ("workers", workers)):
        if val is not None and (isinstance(val, bool) or not isinstance(val, int) or not 1 <= val <= 4096):
            raise ConfigError(f"{name} = {val!r}: allowed an integer in [1, 4096]")
    k = get_kind(kind)
    tasks = prepare_tasks(kind, list(specs), params, base_dir)   # raises before anything is written
    out = Path(out_dir)
    foreign = _foreign_run(out, k.name, tasks, table, metadata)
    if foreign is not None and not overwrite:
        raise ConfigError(f"--out {out_dir}: the folder holds {foreign}; pass --overwrite to replace it, or "
                          "choose another folder")
    runner = ("serial" if serial else "dask" if (workers or scheduler or client) else "pool")
    rows: dict[str, dict] = {}
    todo, redo = [], []
    for t in tasks:   # read only: nothing is written before the runner is ready
        row = None if foreign is not None else _read_row(out / TASKS / t.task_id / RESULT)
        if row is not None and (row.get("status") == "ok" or not retry_errors):
            rows[t.task_id] = row
        else:
            todo.append(t)
            if row is not None:
                redo.append(t)
    dask_client, owned = (None, [])
    if runner == "dask" and todo:   # connect (or start the local cluster) before writing anything
        dask_client, owned = _connect_dask(workers, scheduler, client, log)
    try:
        if foreign is not None:
            _remove_sweep(out, table)
        return _run(k, tasks, rows, todo, redo, out, runner, jobs, dask_client, progress, table, log, metadata)
    finally:
        for obj in owned:   # the client and local cluster started here
            with contextlib.suppress(Exception):
                obj.close()


def _foreign_run(out: Path, kind: str, tasks: list, table: str | None, metadata: Mapping | None) -> str | None:
    """What ``out`` holds that is not this sweep: ``"another sweep ('name', kind …)"``, a
    command's run (:func:`mrinav.io.holds_run`), or None (empty, absent, or this sweep: the
    same task ids, or the same sweep specification)."""
    from mrinav.io import check_out_path, holds_run

    check_out_path(out)
    if not out.is_dir() or table is None:   # without tables there is no sweep record to replace
        return None
    meta_path = out / f"{table or 'results'}.meta.json"
    if meta_path.exists():
        try:
            meta = json.loads(meta_path.read_text())
        except (OSError, ValueError):
            return f"an unreadable sweep record ({meta_path.name})"
        ids = {t.get("task_id") for t in meta.get("tasks", []) if isinstance(t, dict)}
        name = (meta.get("metadata") or {}).get("name")
        new_name = (metadata or {}).get("name")
        new_ids = {t.task_id for t in tasks}
        old_meta, new_meta = meta.get("metadata") or {}, metadata or {}
        same = bool(ids & new_ids) or ids == new_ids or meta.get("sweep_id") == sweep_identity(kind, tasks)
        if name is not None and new_name is not None:   # sweep files: the same name, and the same file or spec
            same = name == new_name and (same or old_meta.get("spec") == new_meta.get("spec")
                                         or (old_meta.get("source") is not None
                                             and old_meta.get("source") == new_meta.get("source")))
        same = same and meta.get("kind") == kind
        if same:
            return None
        return f"another sweep ({repr(name) + ', ' if name else ''}kind {meta.get('kind')}, {len(ids)} tasks)"
    held = holds_run(out)
    if held is not None:
        return held
    if (out / TASKS).is_dir() and any((out / TASKS).iterdir()):
        return "the tasks of another sweep (no sweep record)"
    return None


def sweep_identity(kind: str, tasks: Sequence[Task]) -> str:
    """A hash of the kind and the tasks' resolved specifications, without the mrinav
    version: the same sweep under another version has the same identity."""
    text = json.dumps([kind, sorted(json.dumps(t.spec, sort_keys=True, default=_default) for t in tasks)])
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _remove_sweep(out: Path, table: str | None) -> None:
    """Remove a previous sweep's (or run's) files from ``out``: its tasks, tables and record."""
    from mrinav.io import holds_run, remove_run

    shutil.rmtree(out / TASKS, ignore_errors=True)
    stem = table or "results"
    for f in out.glob(f"{stem}.*"):
        if f.is_file():
            f.unlink(missing_ok=True)
    if holds_run(out) is not None:
        remove_run(out)


def _run(k, tasks, rows, todo, redo, out, runner, jobs, dask_client, progress, table, log, metadata) -> Results:
    (out / TASKS).mkdir(parents=True, exist_ok=True)
    clean_stale_parts(out)
    for t in redo:
        shutil.rmtree(out / TASKS / t.task_id, ignore_errors=True)
    if table:
        atomic_write_json(out / f"{table}.meta.json", {
            "kind": k.name, "n_tasks": len(tasks), "sweep_id": sweep_identity(k.name, tasks),
            "metadata": dict(metadata or {}),
            "tasks": [{"task_id": t.task_id, "params": t.params} for t in tasks]})
    res = Results()
    res.n_skipped = len(rows)
    res.n_run = 0
    if len(rows) and log:
        log(f"{len(rows)} of {len(tasks)} tasks finished before (skipped)")

    from tqdm import tqdm

    enabled = sys.stderr.isatty() if progress is None else bool(progress)
    bar = tqdm(total=len(tasks), initial=len(rows), desc=f"sweep {k.name}", unit="task", disable=not enabled,
               dynamic_ncols=True)
    errors = 0

    def on_row(row: dict) -> None:
        nonlocal errors
        rows[row["task_id"]] = row
        res.n_run += 1
        if row.get("status") != "ok":
            errors += 1
            bar.set_postfix(errors=errors)
        bar.update(1)

    t0 = time.perf_counter()
    try:
        if todo:
            if runner == "serial":
                _run_serial(todo, k, out, on_row)
            elif runner == "pool":
                _run_pool(todo, k, out, min(jobs or default_jobs(), len(todo)), on_row, log)
            else:
                _run_dask(todo, k, out, on_row, dask_client)
    finally:
        bar.close()
        clean_stale_parts(out)   # the .part folders of workers that were killed or interrupted
        res.wall_s = time.perf_counter() - t0
        by_id = {t.task_id: t for t in tasks}
        for t in tasks:
            if t.task_id in rows:
                row = dict(rows[t.task_id])
                row["params"] = by_id[t.task_id].params   # this sweep's names for the grid values
                res.append(row)
        res.files = []
        if table:
            from mrinav.sweep.table import write_tables

            res.files = write_tables(list(res), out, stem=table)
    return res


def run_sweep(source: str | Path | Mapping, out_dir: str | Path, **kwargs: Any) -> Results:
    """Expand a sweep file (or dict, :mod:`mrinav.sweep.spec`) and run it with
    :func:`run_tasks` (keyword arguments as there); relative paths in it are taken from the
    file's folder. Raises :class:`ConfigError` before anything starts for a bad spec."""
    from mrinav.sweep.spec import load_sweep

    sw = load_sweep(source)
    meta = {"name": sw.spec.name, "description": sw.spec.description, "axes": sw.axes,
            "spec": sw.spec.model_dump(mode="json"),
            "source": str(Path(source).resolve()) if isinstance(source, (str, Path)) else None}
    return run_tasks(sw.spec.kind, sw.specs, out_dir, params=sw.params, base_dir=sw.base_dir,
                     metadata=meta, **kwargs)
