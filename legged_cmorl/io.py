"""Atomic file writes: a checkpoint or export is either complete on disk or absent, never half-written.

A write goes to a temporary beside its target, named `.NAME.PID-XXXXXXXX.tmp` after the file and the writing
process. A process killed mid-write (SIGKILL, power loss) leaves that temporary behind; the next run or export in
the folder calls `remove_stale_temporaries`, which removes the ones whose writer no longer runs.

The files (and folders) get the mode any other tool would give them, 0666 (0777) less the umask: the private
temporary file that makes the write atomic (mkstemp's 0600) never shows in the result.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import tempfile
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

# `.NAME.PID-XXXXXXXX.tmp` (files written before the PID was part of the name: `.NAME.XXXXXXXX.tmp`)
ATOMIC_TEMPORARY = re.compile(r"^\..+\.(?:(\d+)-)?[a-z0-9_]+\.tmp$")


def temporary_prefix(name: str) -> str:
    """The name prefix of this process's temporaries for `name`: `.NAME.PID-`."""
    return f".{name}.{os.getpid()}-"


def _writer_gone(pid: str | None) -> bool:
    """True unless process `pid` is running (no PID: a temporary from before names carried one)."""
    if pid is None:
        return True
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return True
    except PermissionError:  # running, as another user
        return False
    except (OverflowError, ValueError):
        return True
    return False


def remove_stale_temporaries(folder: str | os.PathLike, pattern: re.Pattern[str] = ATOMIC_TEMPORARY) -> list[Path]:
    """Remove the entries of `folder` whose name matches `pattern` (group 1: the writer's PID, optional) and whose
    writer no longer runs; returns what was removed. A symlink is removed itself, never followed."""
    folder = Path(folder)
    removed: list[Path] = []
    if not folder.is_dir():
        return removed
    for entry in sorted(folder.iterdir()):
        match = pattern.match(entry.name)
        if match is None or not _writer_gone(match.group(1)):
            continue
        _remove(entry)
        removed.append(entry)
    return removed


def _remove(entry: Path) -> None:
    """`entry` removed: a folder with its contents, a file or a symlink itself (never what a link points to)."""
    if entry.is_dir() and not entry.is_symlink():
        shutil.rmtree(entry)
    else:
        entry.unlink()


def _present(entry: Path) -> bool:
    """`entry` exists, or is a symlink (a dangling one included: `exists()` follows links)."""
    return entry.is_symlink() or entry.exists()


def present_entries(folder: str | os.PathLike, names: Iterable[str]) -> list[str]:
    """Those of `names` that exist in `folder` (a dangling symlink counts), in the order given."""
    folder = Path(folder)
    return [name for name in names if _present(folder / name)]


def remove_entries(folder: str | os.PathLike, names: Iterable[str]) -> list[Path]:
    """Remove the entries `names` of `folder` (plain names, no separators), those that exist; returns what was
    removed. A symlink is removed itself, never followed: a run folder's `checkpoints` linked elsewhere loses the
    link, not the files it points to."""
    folder = Path(folder)
    removed: list[Path] = []
    for name in names:
        if not name or name in (".", "..") or "/" in name or os.sep in name:
            raise ValueError(f"remove_entries: {name!r} is not a plain entry name")
        entry = folder / name
        if _present(entry):
            _remove(entry)
            removed.append(entry)
    return removed


def current_umask() -> int:
    """The process umask, read from /proc where it is shown (os.umask can only read it by setting it)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def default_mode(folder: bool = False) -> int:
    """The mode open() / mkdir() would give a new file (folder): 0o666 (0o777) less the umask."""
    return (0o777 if folder else 0o666) & ~current_umask()


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside `path`; on success it is fsynced and renamed onto `path`, on error removed.

    Rename within one directory is atomic on POSIX, so readers see either the old file or the new one.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=temporary_prefix(path.name), suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.chmod(tmp, default_mode())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_with(path: str | os.PathLike, writer: Callable[[Path], None]) -> None:
    """Run `writer(tmp_path)` and move the result onto `path` atomically (for libraries that write by filename)."""
    with atomic_path(path) as tmp:
        writer(tmp)
