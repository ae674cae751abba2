"""Atomic output (a result file is either complete or absent, never truncated) and run
folders (:func:`claim_run_dir`: a command's ``--out`` folder is checked before anything is
written, a folder holding another run is refused unless overwritten, and an overwrite
removes the old run's files first)."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterable, Iterator

import numpy as np


def _default(o: Any):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success rename it onto ``path``.

    The rename is atomic on POSIX, so readers see either the old file or the complete new
    one. On an exception the temporary file is removed and ``path`` is untouched.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part" + path.suffix, dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


@contextmanager
def work_folder(folder: str | Path | None, prefix: str) -> Iterator[Path]:
    """``folder`` as a Path (kept afterwards), or, if it is None, a new temporary folder
    named ``prefix…`` that is removed when the ``with`` block ends (also on an error)."""
    if folder is not None:
        yield Path(folder)
        return
    tmp = tempfile.mkdtemp(prefix=prefix)
    try:
        yield Path(tmp)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def atomic_write_json(path: str | Path, data: Any) -> None:
    """Write ``data`` as indented JSON to ``path`` atomically (NumPy types converted)."""
    atomic_write_text(path, json.dumps(data, indent=1, default=_default) + "\n")


# ---------------------------------------------------------------------------------------
# Run folders
# ---------------------------------------------------------------------------------------

#: The record a command leaves in its ``--out`` folder: which command, whether it
#: completed, and the files it wrote (what ``--overwrite`` removes).
RUN_RECORD = ".mrinav-run.json"
RUN_FORMAT = "mrinav-run/1"
#: Files that mark a folder written by a mrinav command of an earlier version (no record),
#: looked for in the folder and in the sub-folders ``mrinav demo`` writes (``LEGACY_SUBDIRS``);
#: ``--overwrite`` removes the names ``LEGACY_GLOBS`` there, and nothing deeper.
LEGACY_MARKERS = ("summary.json", "steerability.json", "checkpoint.pkl", "checkpoint.npz", "trajectory.npz",
                  "policy.zip", "results.meta.json")
LEGACY_GLOBS = ("summary.json", "steerability.json", "checkpoint.pkl", "checkpoint.npz", "trajectory.npz",
                "trajectory.xyz", "snapshots.png", "snapshot_final.png", "forces.png", "chains.png", "animation.gif",
                "episode.png", "episode.gif", "fig2*.png", "required_gradient.png", "policy.zip", "policy.json",
                "best_policy.zip", "best_policy.json", "evaluations.json", "learning_curve.png", "hyperparams.toml",
                "tb", ".*.part*", "nmpc*.png", "nmpc*.gif", "nmpc*.json")
LEGACY_SUBDIRS = ("", "steerability/paper", "steerability/corrected", "chains-80", "navigate/zero", "navigate/push",
                  "nmpc")


def _config_error(msg: str) -> Exception:
    from mrinav.config import ConfigError

    return ConfigError(msg)


def check_out_path(path: str | Path, flag: str = "--out") -> Path:
    """``path`` as an output folder: refused (one-line :class:`~mrinav.config.ConfigError`,
    nothing created) if it or one of its parents is a file, or if the folder (or its nearest
    existing parent) is not writable."""
    p = Path(path).expanduser()
    if p.exists() and not p.is_dir():
        raise _config_error(f"{flag} {path}: is a file, not a folder")
    parent = p
    while not parent.exists():
        if parent.parent == parent:
            break
        parent = parent.parent
    if parent.exists() and not parent.is_dir():
        raise _config_error(f"{flag} {path}: {parent} is a file, not a folder")
    if parent.exists() and not os.access(parent, os.W_OK | os.X_OK):
        raise _config_error(f"{flag} {path}: {parent} is not writable")
    return p


def _files_below(root: Path) -> set[str]:
    return {str(f.relative_to(root)) for f in root.rglob("*") if f.is_file() or f.is_symlink()}


def read_run_record(path: str | Path) -> dict | None:
    """The run record of folder ``path`` (None if there is none or it is unreadable)."""
    f = Path(path) / RUN_RECORD
    try:
        rec = json.loads(f.read_text())
    except (OSError, ValueError):
        return None
    return rec if isinstance(rec, dict) and rec.get("format") == RUN_FORMAT else None


def holds_run(path: str | Path) -> str | None:
    """What run folder ``path`` holds: ``"mrinav simulate"`` (its record's command), ``"an
    earlier mrinav run"`` (a legacy output name at most one level down), or None."""
    p = Path(path)
    if not p.is_dir():
        return None
    rec = read_run_record(p)
    if rec is not None:
        return f"a mrinav {rec.get('command', '?')} run"
    if (p / RUN_RECORD).exists():
        return "a mrinav run"
    for sub in LEGACY_SUBDIRS:
        for name in LEGACY_MARKERS:
            if (p / sub / name).exists():
                return f"an earlier mrinav run ({Path(sub) / name})"
    return None


def _remove_files(root: Path, rel: Iterable[str]) -> None:
    dirs = set()
    for r in rel:
        f = root / r
        if root.resolve() not in f.resolve().parents and not f.is_symlink():
            continue   # a record naming something outside the folder is not followed
        if f.is_dir() and not f.is_symlink():
            shutil.rmtree(f, ignore_errors=True)
        else:
            f.unlink(missing_ok=True)
        dirs.update(p for p in f.parents if p != root and root in p.parents)
    for d in sorted(dirs, key=lambda d: len(d.parts), reverse=True):
        with contextlib.suppress(OSError):
            d.rmdir()   # only empty folders


def _legacy_outputs(root: Path) -> set[str]:
    """The files (and folders) below ``root`` with the names an earlier version's runs wrote."""
    return {str(f.relative_to(root)) for sub in LEGACY_SUBDIRS if (root / sub).is_dir()
            for g in LEGACY_GLOBS for f in (root / sub).glob(g)}


def remove_run(path: str | Path) -> None:
    """Remove the files of the run in folder ``path``: those its record lists (all but the
    files that were there before the run, for a run that did not complete), or the legacy
    output names; other files in the folder stay."""
    root = Path(path)
    rec = read_run_record(root)
    if rec is not None and isinstance(rec.get("files"), list):
        _remove_files(root, [str(x) for x in rec["files"]])
    elif rec is not None and isinstance(rec.get("preexisting"), list):
        keep = {str(x) for x in rec["preexisting"]}
        _remove_files(root, sorted(_files_below(root) - keep - {RUN_RECORD}))
    else:
        _remove_files(root, sorted(_legacy_outputs(root)))
    (root / RUN_RECORD).unlink(missing_ok=True)


class RunDir:
    """An output folder claimed by a command (:func:`claim_run_dir`). :meth:`start`, called
    right before the first output is written, removes the old run's files (an overwrite),
    creates the folder and records the run as started; :meth:`finish` records the files the
    run wrote."""

    def __init__(self, path: Path, command: str, remove_old: bool = False, resumed: dict | None = None):
        self.path, self.command, self.remove_old, self.resumed = path, command, remove_old, resumed
        self.preexisting: set[str] = set()
        self.started = False

    def _write(self, complete: bool) -> None:
        rec: dict = {"format": RUN_FORMAT, "command": self.command, "complete": complete,
                     "preexisting": sorted(self.preexisting)}
        if complete:
            rec["files"] = sorted(_files_below(self.path) - self.preexisting - {RUN_RECORD})
        atomic_write_json(self.path / RUN_RECORD, rec)

    def start(self, *_: Any) -> Path:
        """Prepare the folder for writing (idempotent); returns its path."""
        if not self.started:
            if self.remove_old:
                remove_run(self.path)
            if self.resumed is not None and "preexisting" in self.resumed:
                self.preexisting = {str(x) for x in self.resumed["preexisting"]}
            elif self.resumed is not None:   # an earlier version's run, continued: its outputs are the run's
                below = _files_below(self.path) if self.path.is_dir() else set()
                legacy = _legacy_outputs(self.path) if self.path.is_dir() else set()
                self.preexisting = {f for f in below if not any(f == x or f.startswith(x + "/") for x in legacy)}
            else:
                self.preexisting = _files_below(self.path) if self.path.is_dir() else set()
            self.path.mkdir(parents=True, exist_ok=True)
            self._write(complete=False)
            self.started = True
        return self.path

    def finish(self) -> None:
        """Record the run as complete with the files it wrote."""
        self.start()
        self._write(complete=True)


def claim_run_dir(path: str | Path, command: str, *, overwrite: bool = False, resume: bool = False,
                  flag: str = "--out") -> RunDir:
    """Claim ``path`` as the output folder of ``command`` (``"simulate"``…), once every input
    has been validated; nothing is written until :meth:`RunDir.start`.

    Refused with a one-line :class:`~mrinav.config.ConfigError`: a path that is or lies below
    a file, an unwritable folder, and a folder that already holds a run, unless ``overwrite``
    (the old run's files are removed at :meth:`RunDir.start`; other files stay) or ``resume``
    (a run of the same command, continued).
    """
    p = check_out_path(path, flag)
    held = holds_run(p)
    if held is None:
        return RunDir(p, command)
    rec = read_run_record(p)
    if resume and (rec is None or rec.get("command") == command):
        return RunDir(p, command, resumed=rec or {})
    if not overwrite:
        hint = "pass --overwrite to replace it" + (" or --resume to continue it" if command == "simulate" else "")
        raise _config_error(f"{flag} {path}: the folder already holds {held}; {hint}, or choose another folder")
    return RunDir(p, command, remove_old=True)
