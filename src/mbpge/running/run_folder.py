"""A run folder ``OUT/<task>/<label>/seed<seed>``: the one object that owns a run's paths, its
record (``config.yaml``, ``summary.json``), its single-writer lock and its checkpoint rotation.

Its files: ``config.yaml`` (what ran), ``progress.csv`` (one row per iteration),
``evaluations.csv`` (with ``--eval-every``: one row per periodic evaluation),
``tensorboard/``, ``checkpoints/latest.pt`` and ``previous.pt``, ``summary.json`` once
finished (``summary_<steps>.json``: a shorter run's, kept when it was extended), and ``.lock``
(held by the process that writes the folder).
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import logging
import math
import os
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, TypeVar

import yaml

from mbpge.checkpoint import (
    CheckpointError,
    atomic_torch_save,
    load_checkpoint,
    write_text_atomic,
)
from mbpge.config import ConfigError

log = logging.getLogger("mbpge")
T = TypeVar("T")


class FolderInUse(ConfigError):
    """Another process holds the folder's lock: it is writing this run now."""


def is_utf8(text: str) -> bool:
    """``text`` is valid UTF-8: the bytes of a non-UTF-8 argument (``$'\\xff'``) reach Python
    as surrogates, which no record, log or TensorBoard file can be written with."""
    try:
        text.encode()
    except UnicodeEncodeError:
        return False
    return True


def check_writable(path: Path) -> None:
    """:class:`ConfigError` unless ``path`` is, or can be made as, a folder this process can
    write: checked before anything is written anywhere."""
    if not is_utf8(str(path)):
        raise ConfigError(f"--out {os.fsencode(path)!r} is not UTF-8; the records, logs and "
                          "TensorBoard files of a run need a UTF-8 path")  # fmt: skip
    p = Path(os.path.abspath(path))
    for parent in (p, *p.parents):
        if parent.exists():
            if not parent.is_dir():
                raise ConfigError(f"--out: {parent} is a file, not a folder; give a folder path")
            if not os.access(parent, os.W_OK | os.X_OK):
                raise ConfigError(f"--out: {parent} is not writable by this user")
            return


class RunFolder:
    """The files of one run. Every write goes through here; reads of damaged files are
    :class:`ConfigError` or :class:`CheckpointError` that say which file and what is wrong."""

    RECORD, PROGRESS, EVALUATIONS, SUMMARY = (
        "config.yaml", "progress.csv", "evaluations.csv", "summary.json"
    )  # fmt: skip
    """The names of a run folder's files: what readers look for (a folder holding one is a run
    folder)."""
    MARKERS = (RECORD, PROGRESS, EVALUATIONS, SUMMARY)

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.record_path = self.path / self.RECORD
        self.progress_path = self.path / self.PROGRESS
        self.evaluations_path = self.path / self.EVALUATIONS
        self.summary_path = self.path / self.SUMMARY
        self.tensorboard_path = self.path / "tensorboard"
        self.checkpoints = self.path / "checkpoints"
        self.latest = self.checkpoints / "latest.pt"
        self.previous = self.checkpoints / "previous.pt"
        self.lock_path = self.path / ".lock"

    def __repr__(self) -> str:
        return f"RunFolder({str(self.path)!r})"

    # --- state --------------------------------------------------------------------------------
    @property
    def finished(self) -> bool:
        return self.summary_path.exists()

    @property
    def started(self) -> bool:
        """Anything of a run is here (``train`` refuses to start over it, ``--resume`` takes
        it up): a record, a progress file or a checkpoint."""
        return any(
            p.exists() for p in (self.record_path, self.progress_path, *self.checkpoint_files())
        )

    def checkpoint_files(self) -> list[Path]:
        if not self.checkpoints.is_dir():
            return []
        return [p for p in (self.latest, self.previous) if p.exists()]

    # --- the lock -----------------------------------------------------------------------------
    @contextlib.contextmanager
    def lock(self) -> Iterator[None]:
        """Hold the folder for this process, or raise :class:`FolderInUse` naming the holder.
        An OS lock (``fcntl.flock``): it dies with its process, so a killed run never blocks
        ``--resume``. A process that writes nothing else leaves the folder as it found it: a
        ``.lock`` that was there gets back its bytes and times, one it made is removed, and so
        are the folders it made for it."""
        if self.lock_path.is_symlink() or self.lock_path.is_dir():  # not a lock file of its own
            what = "a symbolic link" if self.lock_path.is_symlink() else "a folder"
            raise ConfigError(f"{self.lock_path} is {what}; a run folder's lock is a file of "
                              f"its own: remove it (nothing was written)")  # fmt: skip
        made = [p for p in (self.path, *self.path.parents) if not p.exists()]
        before = self.lock_path.stat() if self.lock_path.is_file() else None
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            fd = os.open(self.lock_path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o666)
        except OSError as e:
            raise ConfigError(f"cannot write the run folder {self.path}: {e.strerror}") from None
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "unknown"
                raise FolderInUse(
                    f"{self.path} is being written by another process (pid {holder}); wait "
                    "for it to end or choose another --out or --label"
                ) from None
            old = os.pread(fd, 64, 0)
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
            try:
                yield
            finally:
                self.release(fd, old, before, made)
        finally:
            os.close(fd)  # releases the lock

    def release(self, fd: int, old: bytes, before: os.stat_result | None, made: list[Path]):
        """Put the lock file back as :meth:`lock` found it (still holding it): its bytes and
        times where it was there; gone, with the folders made for it, where nothing else was
        written into them."""
        with contextlib.suppress(OSError):
            if before is not None:
                os.ftruncate(fd, 0)
                os.pwrite(fd, old, 0)
                os.utime(self.lock_path, ns=(before.st_atime_ns, before.st_mtime_ns))
            elif not any(p != self.lock_path for p in self.path.iterdir()):
                self.lock_path.unlink()
                for folder in made:  # the deepest first
                    folder.rmdir()

    # --- records ------------------------------------------------------------------------------
    def read_record(self) -> dict[str, Any]:
        """``config.yaml`` as a dict; :class:`ConfigError` if missing, unreadable or not a
        run record."""
        what = f"{self.record_path} (the record of the run in this folder)"
        if not self.record_path.is_file():
            raise ConfigError(f"{what} is missing; this folder's run cannot be checked")
        try:
            record = yaml.safe_load(self.record_path.read_text())
        except (yaml.YAMLError, UnicodeDecodeError) as e:
            first = str(e).splitlines()[0] if str(e) else type(e).__name__
            raise ConfigError(f"{what} is not valid YAML ({first})") from None
        if not isinstance(record, dict) or not isinstance(record.get("config"), dict):
            raise ConfigError(f"{what} is empty or is not a run record (no 'config' mapping)")
        return record

    def write_record(self, record: dict[str, Any]) -> None:
        write_text_atomic(self.record_path, yaml.safe_dump(record, sort_keys=False))

    def write_summary(self, summary: dict[str, Any]) -> None:
        """``summary.json``, strict JSON: a value that is not finite is written as null and
        named under ``not_finite`` with what it was."""
        bad = {
            k: repr(v) for k, v in summary.items() if isinstance(v, float) and not math.isfinite(v)
        }
        if bad:
            summary = {
                **{k: (None if k in bad else v) for k, v in summary.items()},
                "not_finite": bad,
            }
        write_text_atomic(self.summary_path, json.dumps(summary, indent=2, allow_nan=False))

    def read_summary(self) -> dict[str, Any]:
        """``summary.json`` as a dict ({} where it cannot be read)."""
        try:
            summary = json.loads(self.summary_path.read_text())
        except (OSError, ValueError):
            return {}
        return summary if isinstance(summary, dict) else {}

    def check_summary_aside(self, steps: int) -> None:
        """:class:`ConfigError` where :meth:`set_summary_aside` could not keep the summary."""
        kept = self.path / f"summary_{steps}.json"
        if kept.exists():
            raise ConfigError(f"{kept} already exists; move it away to extend {self.path}")

    def set_summary_aside(self, steps: int) -> Path:
        """Keep the summary of the run to ``steps`` as ``summary_<steps>.json`` before the run is
        extended (the folder is unfinished again until the longer run writes its own)."""
        self.check_summary_aside(steps)
        kept = self.path / f"summary_{steps}.json"
        self.summary_path.rename(kept)
        return kept

    # --- checkpoints --------------------------------------------------------------------------
    def save_checkpoint(self, state: dict[str, Any]) -> Path:
        """``latest.pt`` written completely under a unique temp name, then renamed into place;
        the one it replaces becomes ``previous.pt``."""
        atomic_torch_save(state, self.latest, keep_old_as=self.previous)
        return self.latest

    def load_checkpoint(self) -> dict[str, Any] | None:
        """The newest readable checkpoint's state: ``latest.pt``, else ``previous.pt`` (a
        damaged latest, or a crash between the two renames of :meth:`save_checkpoint`) with
        a one-line warning. None if the folder has no checkpoint file;
        :class:`CheckpointError` if none of them can be read."""
        found = self.first_usable(lambda state, path: state, "using")
        return None if found is None else found[0]

    def first_usable(self, use: Callable[[dict[str, Any], Path], T], verb: str):
        """``(use(state, path), path)`` of the newest checkpoint file that loads and that
        ``use`` accepts (it raises :class:`CheckpointError` for one it does not), with a
        one-line warning ('...; VERB previous.pt') when that is not ``latest.pt``; None without
        checkpoint files; :class:`CheckpointError` naming every failure when none will do."""
        errors = []
        for path in self.checkpoint_files():
            try:
                value = use(load_checkpoint(path), path)
            except CheckpointError as e:
                errors.append(str(e))
                continue
            if path != self.latest:
                why = errors[0] if errors else f"{self.latest} does not exist"
                log.warning("warning: %s; %s %s", why, verb, path)
            return value, path
        if errors:
            raise CheckpointError(
                f"no usable checkpoint in {self.checkpoints}: " + "; ".join(errors)
            )
        return None

    def remove_stale_temps(self) -> None:
        """Temp files of writes that a crash cut short (never renamed into place)."""
        for d in (self.path, self.checkpoints):
            if d.is_dir():
                for tmp in d.glob("*.tmp"):
                    tmp.unlink(missing_ok=True)
