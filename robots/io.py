"""Safe output files: atomic writes, finite-only JSON, writability checks and staged output folders.

Every result file of the project goes through here so that a crash or a Ctrl-C never leaves a
half-written file, a folder of earlier results is never mixed with new ones, and no JSON holds ``NaN``
(not JSON; most readers reject it).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import signal
import tempfile
from collections.abc import Iterator
from pathlib import Path

__all__ = [
    "OutputError",
    "atomic_write_bytes",
    "atomic_write_json",
    "atomic_write_text",
    "check_output_dir",
    "check_output_file",
    "finite_json",
    "ignore_sigint",
    "sigterm_as_interrupt",
    "staged_dir",
]


class OutputError(ValueError):
    """An output path cannot be written, or would overwrite earlier results without ``overwrite``."""


def finite_json(obj: object) -> object:
    """``obj`` with every non-finite float (NaN, +-inf) replaced by ``None`` (JSON ``null``), recursively.

    Tuples become lists, numpy scalars and arrays plain Python values (what ``json`` writes anyway).
    """
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: finite_json(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [finite_json(v) for v in obj]
    if hasattr(obj, "tolist"):  # numpy scalar or array
        return finite_json(obj.tolist())
    return obj


def _umask_mode(full: int) -> int:
    """``full`` (0o666 files, 0o777 folders) less the process umask: what ``open`` / ``mkdir`` would give
    (``mkstemp`` and ``mkdtemp`` make private 0o600 / 0o700 entries)."""
    mask = os.umask(0)
    os.umask(mask)
    return full & ~mask


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file in the same folder and ``os.replace``.

    Readers (and a Ctrl-C) see either the previous file or the complete new one, never a partial file.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.chmod(tmp, _umask_mode(0o666))
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    return path


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """:func:`atomic_write_bytes` of UTF-8 text."""
    return atomic_write_bytes(path, text.encode())


def atomic_write_json(path: str | os.PathLike, obj: object, indent: int | None = 1) -> Path:
    """Write ``obj`` as JSON atomically; non-finite floats become ``null`` (:func:`finite_json`)."""
    return atomic_write_text(path, json.dumps(finite_json(obj), indent=indent, allow_nan=False) + "\n")


def _nearest_existing(path: Path) -> Path:
    p = path.absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def _probe_dir(directory: Path, what: str) -> None:
    """Raise :class:`OutputError` unless a file can be created in the existing folder ``directory``."""
    if not directory.is_dir():
        raise OutputError(f"cannot write {what}: {directory} is not a folder")
    try:
        # os.access says yes to root on a read-only file system: create (and remove) a file instead.
        with tempfile.TemporaryFile(dir=directory):
            pass
    except OSError as e:
        raise OutputError(f"cannot write {what}: folder {directory} is not writable ({e.strerror or e})") from None


def check_output_file(path: str | os.PathLike, what: str = "output file", overwrite: bool = False) -> Path:
    """Check before a run that ``path`` can be written (its folder exists or can be made, and is writable).

    Creates nothing. Raises :class:`OutputError` when the path is a folder, when a parent is a file, when
    the folder is not writable, or when the file exists and ``overwrite`` is False.
    """
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"cannot write {what} {path}: it is a folder")
    if path.exists() and not overwrite:
        raise OutputError(f"{what} {path} exists; pass --overwrite to replace it")
    _probe_dir(_nearest_existing(path.parent), f"{what} {path}")
    return path


def check_output_dir(
    path: str | os.PathLike, what: str = "output folder", overwrite: bool = False, markers: tuple[str, ...] = ()
) -> Path:
    """Check before a run that the folder ``path`` can be written; a non-empty one needs ``overwrite``.

    ``overwrite`` replaces a folder as a whole, so it is refused unless the folder holds one of
    ``markers`` (glob patterns of what an earlier output of the same kind holds, e.g. ``results.json``):
    ``--out . --overwrite`` must not delete a working folder. The current folder and those above it are
    never replaced. Creates nothing. Raises :class:`OutputError`.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise OutputError(f"cannot use {what} {path}: it is a file")
    if path.is_dir() and any(path.iterdir()):
        if not overwrite:
            raise OutputError(f"{what} {path} is not empty; pass --overwrite to replace its contents")
        cwd = Path.cwd().resolve()
        if path.resolve() == cwd or path.resolve() in cwd.parents:
            raise OutputError(f"{what} {path} is the current folder or above it; it is never replaced")
        if markers and not any(any(path.glob(m)) for m in markers):
            raise OutputError(
                f"{what} {path} is not empty and holds no {' / '.join(markers)}: not an earlier output of this "
                "command, so --overwrite will not replace it; choose another folder"
            )
    # The staging folder (see staged_dir) is made beside the target, so the parent must be writable too.
    _probe_dir(_nearest_existing(path.parent), f"{what} {path}")
    return path


@contextlib.contextmanager
def staged_dir(
    path: str | os.PathLike, overwrite: bool = False, keep_on_interrupt: bool = False, markers: tuple[str, ...] = ()
) -> Iterator[Path]:
    """Fill a fresh staging folder beside ``path``; on success it replaces ``path`` as a whole.

    Yields the staging folder. On normal exit the previous ``path`` (if any) is removed and the staging
    folder renamed to ``path``, so ``path`` holds only this run's files. On an exception (Ctrl-C included)
    the staging folder is removed and ``path`` is left as it was; with ``keep_on_interrupt``, a
    KeyboardInterrupt keeps the staging folder instead (e.g. the checkpoints of a stopped training run)
    and attaches its path to the exception as ``staged``.

    Raises:
        OutputError: see :func:`check_output_dir` (``overwrite``, ``markers``).
    """
    path = Path(path)
    check_output_dir(path, overwrite=overwrite, markers=markers)
    path.parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(dir=path.parent, prefix=f".{path.name}.partial-"))
    os.chmod(stage, _umask_mode(0o777))
    try:
        yield stage
    except KeyboardInterrupt as e:
        with ignore_sigint():  # a second Ctrl-C must not cut the clean-up short
            if keep_on_interrupt and any(stage.iterdir()):
                e.staged = stage  # type: ignore[attr-defined]
            else:
                shutil.rmtree(stage, ignore_errors=True)
        raise
    except BaseException:
        with ignore_sigint():
            shutil.rmtree(stage, ignore_errors=True)
        raise
    with ignore_sigint():  # the swap is two renames: do not let a Ctrl-C fall between them
        old = None
        try:
            if path.exists():
                old = Path(tempfile.mkdtemp(dir=path.parent, prefix=f".{path.name}.old-"))
                os.replace(path, old / "previous")
            os.replace(stage, path)
        except OSError:
            if old is not None and (old / "previous").exists() and not path.exists():
                os.replace(old / "previous", path)  # put the previous results back
                shutil.rmtree(old, ignore_errors=True)
            shutil.rmtree(stage, ignore_errors=True)
            raise
        if old is not None:  # only once the new folder is in place
            shutil.rmtree(old, ignore_errors=True)


@contextlib.contextmanager
def _signal_handled(signum: int, handler: object) -> Iterator[None]:
    """``handler`` for ``signum`` inside the block, the previous one restored after (main thread only:
    elsewhere Python refuses to set handlers, and the block runs unchanged)."""
    try:
        previous = signal.signal(signum, handler)
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signum, previous)


def ignore_sigint() -> contextlib.AbstractContextManager[None]:
    """Ignore SIGINT (Ctrl-C) inside the block (main thread only; elsewhere a no-op).

    Processes started inside the block inherit the ignored signal (through fork and exec alike), so
    worker processes leave Ctrl-C to the parent instead of each printing a traceback.
    """
    return _signal_handled(signal.SIGINT, signal.SIG_IGN)


def _raise_interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


def sigterm_as_interrupt() -> contextlib.AbstractContextManager[None]:
    """Inside the block, SIGTERM (``kill PID``, a job scheduler's stop) stops the main thread as a Ctrl-C
    does: a KeyboardInterrupt, so the same clean-up runs (a training run keeps its complete checkpoints).
    Why: a job started in the background (``nohup ... &``) inherits an ignored SIGINT, so Ctrl-C cannot
    reach it and SIGTERM is how it is stopped. Main thread only; elsewhere a no-op.
    """
    return _signal_handled(signal.SIGTERM, _raise_interrupt)
