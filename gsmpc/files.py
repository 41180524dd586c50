"""Safe file writing, below every other part of gsmpc: unique temporary names, write-verify-rename
(atomic_write, commit), the error that names the file (WriteError), and output folders written
aside and swapped in whole (stage_dir, swap_in). It imports nothing of gsmpc, so the controllers'
plan cache and the log writers both use it without one depending on the other."""

from __future__ import annotations

import contextlib
import os
import secrets
from pathlib import Path
from typing import Any, Callable, Iterator

__all__ = ["WriteError", "temp_path", "atomic_write", "commit", "discard", "fsync_dir", "os_cause",
           "stage_dir", "swap_in", "remove_stage", "user_cache_dir"]


class WriteError(OSError):
    """A file could not be written completely; the message names the file and the cause."""


def temp_path(final: Path) -> Path:
    """A temporary name beside ``final``, unique to this process and call: ``A.<token>.mcap.part``.
    Two runs writing the same folder at once never share one."""
    final = Path(final)
    token = f"{os.getpid()}-{secrets.token_hex(3)}"
    suffix = "".join(final.suffixes) or ""
    stem = final.name[: len(final.name) - len(suffix)] if suffix else final.name
    return final.with_name(f"{stem}.{token}{suffix}.part")


def fsync_dir(path: Path) -> None:
    if os.name != "posix":
        return
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def commit(tmp: Path, final: Path, verify: Callable[[Path], None] | None = None) -> Path:
    """Verify ``tmp`` (``verify`` raises if it is not complete and valid), then rename it to
    ``final``; on any failure the temporary file is removed and WriteError raised."""
    try:
        if verify is not None:
            verify(tmp)
        os.replace(tmp, final)
    except BaseException as e:
        discard(tmp)
        if isinstance(e, (KeyboardInterrupt, SystemExit)):
            raise
        raise WriteError(f"could not write {final}: {_cause(e)}") from e
    fsync_dir(Path(final).parent)
    return Path(final)


def os_cause(path: Path) -> str | None:
    """Why the OS refuses to let ``path`` grow (a full disk, a file-size limit), found by trying to
    append one byte; None if it accepts. For writers that report only that they failed."""
    try:
        with open(path, "ab") as fh:
            fh.write(b"\0")
            fh.flush()
            os.fsync(fh.fileno())
    except OSError as e:
        return e.strerror or str(e)
    return None


def discard(tmp: Path | None) -> None:
    if tmp is None:
        return
    with contextlib.suppress(OSError):
        os.unlink(tmp)


def _cause(e: BaseException) -> str:
    if isinstance(e, OSError) and e.strerror:
        return e.strerror
    return str(e) or type(e).__name__


@contextlib.contextmanager
def atomic_write(final: Path, mode: str = "w", verify: Callable[[Path], None] | None = None,
                 **open_kw) -> Iterator[Any]:
    """Write ``final`` through a unique temporary file: flushed, fsynced, verified, renamed.
    Nothing incomplete ever carries the final name."""
    final = Path(final)
    tmp = temp_path(final)
    try:
        with open(tmp, mode, **open_kw) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
    except BaseException as e:
        discard(tmp)
        if isinstance(e, (KeyboardInterrupt, SystemExit, WriteError)):
            raise
        raise WriteError(f"could not write {final}: {_cause(e)}") from e
    commit(tmp, final, verify)


# -- output folders: written aside, swapped in whole --------------------------------------------

def stage_dir(final_dir: Path) -> Path:
    """A fresh hidden folder beside ``final_dir`` in which a run writes its files:
    ``.NAME.<pid>-<token>.tmp``. Stale ones left by a killed run are removed first."""
    final_dir = Path(final_dir)
    parent = final_dir.parent
    parent.mkdir(parents=True, exist_ok=True)
    for old in parent.glob(f".{final_dir.name}.*.tmp"):
        pid = old.name[len(final_dir.name) + 2:].split("-", 1)[0]
        if pid.isdigit() and not _alive(int(pid)):
            _rmtree(old)
    d = parent / f".{final_dir.name}.{os.getpid()}-{secrets.token_hex(3)}.tmp"
    d.mkdir()
    return d


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _rmtree(d: Path) -> None:
    import shutil

    shutil.rmtree(d, ignore_errors=True)


def swap_in(staged: Path, final_dir: Path) -> Path:
    """Replace ``final_dir`` as a whole by ``staged``: a folder holds one run's files, never a mix.
    Runs finishing at the same moment are serialised by an advisory lock on the parent folder; the
    last one to finish wins, whole."""
    import fcntl

    staged, final_dir = Path(staged), Path(final_dir)
    fd = os.open(final_dir.parent, os.O_RDONLY)  # the lock: the output folder itself
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        try:
            old = None
            if final_dir.exists():
                old = final_dir.parent / f".{final_dir.name}.{os.getpid()}-{secrets.token_hex(3)}.old"
                os.replace(final_dir, old)
            os.replace(staged, final_dir)
            fsync_dir(final_dir.parent)
        finally:
            fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)
    if old is not None:
        _rmtree(old)
    return final_dir


def remove_stage(staged: Path) -> None:
    """Remove a staging folder of ``stage_dir`` and what is in it. Anything else is refused: a
    wrong path here (".", the output folder) would delete what it holds."""
    staged = Path(staged)
    if not (staged.name.startswith(".") and staged.name.endswith(".tmp") and staged.name.count(".") >= 3):
        raise ValueError(f"remove_stage: {staged} is not a staging folder of stage_dir (.NAME.<pid>-<token>.tmp)")
    _rmtree(staged)


def user_cache_dir(env: str, name: str) -> Path:
    """A folder of gsmpc's in the user's cache: $ENV, else $XDG_CACHE_HOME/gsmpc/NAME, else
    ~/.cache/gsmpc/NAME."""
    folder = os.environ.get(env)
    if folder:
        return Path(folder)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "gsmpc" / name
