"""Checkpoint files: written atomically, read without ever running code from them."""

from __future__ import annotations

import hashlib
import os
import secrets
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

import numpy as np
import torch

CHECKPOINT_FORMAT = 1

REQUIRED_KEYS = (
    "algo",
    "task",
    "horizon",
    "config",
    "seed",
    "policy",
    "value",
    "real_steps",
    "total_steps",
    "iteration",
    "history",
    "np_rng",
    "torch_gen",
    "env_rng",
    "env_action_rng",
    "extra",
)
"""What :meth:`Algorithm.state_dict` always writes; a checkpoint lacking one is refused."""


def temp_name(path: Path) -> Path:
    """A temp file beside ``path``, unique per process and call (two writers never share one)."""
    return path.with_name(f"{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")


def write_atomic(
    path: str | os.PathLike, write: Callable[[IO[bytes]], None], keep_old_as: Path | None = None
) -> None:
    """Write ``path`` completely (``write(file)``, flushed and fsynced) under a unique temp name,
    then rename it into place, so a crash never leaves a torn file where a complete one was.
    With ``keep_old_as`` the file it replaces is first renamed there. The file gets the
    user's umask (``0o666 & ~umask``), like any file the user creates."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_name(path)
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        if keep_old_as is not None and path.exists():
            os.replace(path, keep_old_as)
        os.replace(tmp, path)
    except BaseException as e:
        tmp.unlink(missing_ok=True)
        reason = os_error_of(e)
        if reason is None or isinstance(e, KeyboardInterrupt):
            raise
        # torch wraps the OS's refusal (disk full, file size limit) in its own errors
        raise OSError(reason.errno, reason.strerror, str(path)) from None


def os_error_of(e: BaseException) -> OSError | None:
    """The OSError an exception is, or was raised from (its cause or context chain)."""
    seen = set()
    while e is not None and id(e) not in seen:
        if isinstance(e, OSError) and e.strerror:
            return e
        seen.add(id(e))
        e = e.__cause__ or e.__context__
    return None


def atomic_torch_save(obj: Any, path: str | os.PathLike, keep_old_as: Path | None = None) -> None:
    """``torch.save(obj)`` to ``path`` through :func:`write_atomic`; a checkpoint (a dict) is
    sealed with the :func:`digest` of its contents under ``sha256``, which
    :func:`load_checkpoint` checks."""
    if isinstance(obj, dict):
        obj = {**{k: v for k, v in obj.items() if k != "sha256"}, "sha256": digest(obj)}
    write_atomic(path, lambda f: torch.save(obj, f), keep_old_as)


def digest(obj: Any) -> str:
    """SHA-256 of a checkpoint's contents (its ``sha256`` entry left out): every tensor's
    dtype, shape and bytes, every array's and plain value's, in a fixed order. Torch's zip
    reader checks no CRC, so bytes damaged inside a tensor would otherwise load silently."""
    h = hashlib.sha256()

    def feed(x: Any) -> None:
        if isinstance(x, torch.Tensor):
            t = x.detach().cpu().contiguous().reshape(-1)
            h.update(f"T{t.dtype}{tuple(x.shape)}".encode())
            h.update(t.view(torch.uint8).numpy().tobytes())
        elif isinstance(x, np.ndarray):
            h.update(f"A{x.dtype}{x.shape}".encode())
            h.update(np.ascontiguousarray(x).tobytes())
        elif isinstance(x, dict):
            h.update(b"{")
            for k in sorted(x, key=repr):
                if k != "sha256" or x is not obj:
                    h.update(repr(k).encode())
                    feed(x[k])
            h.update(b"}")
        elif isinstance(x, list | tuple):
            h.update(b"[" if isinstance(x, list) else b"(")
            for v in x:
                feed(v)
            h.update(b"]")
        else:
            h.update(f"{type(x).__name__}:{x!r};".encode())

    feed(obj)
    return h.hexdigest()


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    write_atomic(path, lambda f: f.write(text.encode()))


class CheckpointError(RuntimeError):
    """A checkpoint that cannot be read (truncated, corrupted, wrong format)."""


def load_checkpoint(path: str | os.PathLike) -> dict[str, Any]:
    """Read a checkpoint with ``weights_only=True``: tensors and plain containers only, so opening
    a file never runs code from it."""
    path = Path(path)
    if path.is_dir():
        raise CheckpointError(
            f"{str(path)!r} is a folder, not a checkpoint file (a run folder keeps its "
            "checkpoints as checkpoints/latest.pt and previous.pt)"
        )
    if not path.is_file():
        raise CheckpointError(f"checkpoint {str(path)!r} does not exist")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises several types for truncated or hostile files
        raise CheckpointError(
            f"checkpoint {str(path)!r} cannot be read safely ({type(e).__name__}); it is "
            "truncated, corrupted or not a checkpoint"
        ) from e
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(
            f"{str(path)!r} is not an mbpge checkpoint (format {CHECKPOINT_FORMAT})"
        )
    missing = [k for k in REQUIRED_KEYS if k not in state]
    if missing:
        raise CheckpointError(f"checkpoint {str(path)!r} is incomplete: it lacks {missing}")
    if "sha256" in state and digest(state) != state["sha256"]:  # older checkpoints have none
        raise CheckpointError(
            f"checkpoint {str(path)!r} is damaged: its contents do not match its checksum"
        )
    return state


def rng_state(gen: np.random.Generator) -> dict:
    return gen.bit_generator.state


def set_rng_state(gen: np.random.Generator, state: dict) -> None:
    gen.bit_generator.state = state
