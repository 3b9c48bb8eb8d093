"""One train.py run per run folder: the lock file ``RUN/.lock``.

This module owns that lock and the emptying of a locked folder.  A run holds an exclusive ``fcntl.flock`` on
``RUN/.lock``, with its pid written in it, from before it changes anything in the folder until it ends; the OS
releases the lock when the process dies, however it dies (``kill -9`` included), and the lock is not passed to
child processes (Python opens the file non-inheritable; the background workers are spawned).  A second run
on the folder (a plain start, ``--force`` or ``--resume``) is refused with the holder's pid
(:class:`RunLock`); a lock file whose lock nobody holds (its run died) is stale and is taken over with a
one-line note.  The file stays in the folder between runs (emptied when a run ends cleanly): removing it
could let two runs lock two different files.  Without ``fcntl`` (Windows) nothing is locked, with a note.
:func:`prepare_run_dir` makes (or with ``--force`` empties) a new run's folder under its lock.
"""
from __future__ import annotations

import errno
import os
import shutil
import sys
from pathlib import Path

try:
    import fcntl
except ImportError:         # pragma: no cover - not POSIX
    fcntl = None

LOCK_NAME = ".lock"


def _running(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True         # another user's process
    return True


class RunLock:
    """The lock of run folder ``run``: :meth:`acquire` (idempotent) takes it or raises ``ValueError`` naming
    the pid that holds it; :meth:`release` (also on leaving a ``with`` block) gives it back."""

    def __init__(self, run):
        self.run = Path(run)
        self.path = self.run / LOCK_NAME
        self._fd = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def acquire(self) -> "RunLock":
        if self._fd is not None:
            return self
        if fcntl is None:   # pragma: no cover - not POSIX
            print(f"note: run directory {str(self.run)!r} is not locked (no fcntl on this system)", file=sys.stderr)
            return self
        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise ValueError(f"cannot lock run directory {str(self.run)!r}: {exc.strerror or exc}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            holder = _read_pid(fd)
            os.close(fd)
            if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise ValueError(f"cannot lock run directory {str(self.run)!r}: {exc.strerror or exc}") from None
            who = f"pid {holder}" if holder is not None else "a process that has not written its pid yet"
            raise ValueError(f"run directory {str(self.run)!r} is in use by another run ({who}, lock "
                             f"{str(self.path)!r}); wait for it to end or stop it, or use another --name") from None
        stale = _read_pid(fd)
        if stale is not None and stale != os.getpid():
            state = "no longer running" if not _running(stale) else "running, but not holding it"
            print(f"note: run directory {str(self.run)!r} had a stale lock of pid {stale} ({state}); taking it over",
                  file=sys.stderr)
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is None:
            return
        fd, self._fd = self._fd, None
        try:
            os.ftruncate(fd, 0)         # an ended run leaves no pid behind: not a stale lock
        finally:
            os.close(fd)                # closing releases the flock

    def __enter__(self) -> "RunLock":
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def _read_pid(fd: int) -> int | None:
    try:
        text = os.pread(fd, 64, 0).decode("ascii", "replace").strip()
        return int(text) if text else None
    except (OSError, ValueError):
        return None


def empty_run_dir(run) -> None:
    """Remove everything in run folder ``run`` except its lock file (``--force``; the caller holds the lock)."""
    for entry in Path(run).iterdir():
        if entry.name == LOCK_NAME:
            continue
        if entry.is_dir() and not entry.is_symlink():
            shutil.rmtree(entry)
        else:
            entry.unlink()


def prepare_run_dir(c, force: bool, lock: RunLock | None = None) -> Path:
    """The folder of a new run of config ``c`` (a TrainConfig), ``out/name``.  The name is a plain folder name
    (it cannot reach outside ``out``); an existing run folder is an error, or with ``force`` is emptied first,
    so that nothing of an earlier run (its best model, its score) survives into the new one; a non-empty
    folder that is not a run is refused.  ``lock`` is taken before anything in the folder changes: a folder
    another run holds is refused, naming its pid."""
    run = Path(c.run.out) / c.run_name
    if lock is not None and (run / LOCK_NAME).is_file():
        lock.acquire()          # a folder in use is refused first, whatever else it holds
    if run.exists() and any(p.name != LOCK_NAME for p in run.iterdir()):
        if not force:
            raise ValueError(f"run directory {str(run)!r} already exists; use --force to start it again or "
                             "--resume to continue")
        if not (run / "config.json").is_file():
            raise ValueError(f"run directory {str(run)!r} is not empty and holds no train.py run (no config.json); "
                             "refusing to clear it")
        if lock is not None:
            lock.acquire()
        empty_run_dir(run)      # all but the lock
    run.mkdir(parents=True, exist_ok=True)
    if not os.access(run, os.W_OK):
        raise ValueError(f"run directory {str(run)!r} is not writable")
    if lock is not None:
        lock.acquire()
    return run
