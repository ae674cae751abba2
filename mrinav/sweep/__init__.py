"""The sweep engine: grids of tasks of one kind, locally or on a Dask cluster (``mrinav sweep``).

- :mod:`mrinav.sweep.registry`: task kinds (``register_task_kind(name, run_fn, validate_fn)``);
- :mod:`mrinav.sweep.kinds`: the shipped kinds ``simulate``, ``steerability``, ``navigate``, ``train``, ``aggregation``
  (``bench_controllers``: :mod:`mrinav.bench.controllers`);
- :mod:`mrinav.sweep.spec`: sweep files (kind, base, grid, zip) and their expansion;
- :mod:`mrinav.sweep.engine`: :func:`run_tasks` / :func:`run_sweep` (validation, hashing,
  resume, serial / process-pool / Dask runners, atomic task folders);
- :mod:`mrinav.sweep.table`: the gathered table (JSON, CSV, Parquet);
- :mod:`mrinav.sweep.provenance`: versions and git commit recorded in every row.

See docs/sweeps.md.
"""

from mrinav.sweep.engine import Results, Task, derive_seed, prepare_tasks, run_sweep, run_tasks, task_hash
from mrinav.sweep.registry import TaskKind, get_kind, kind_names, register_task_kind, resolve_spec_path
from mrinav.sweep.spec import SweepSpec, load_sweep

__all__ = ["run_tasks", "run_sweep", "prepare_tasks", "register_task_kind", "get_kind", "kind_names",
           "resolve_spec_path", "load_sweep", "SweepSpec", "Task", "TaskKind", "Results", "task_hash",
           "derive_seed"]
