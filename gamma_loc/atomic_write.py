"""The one way files are written so that a crash leaves either the old file or the new one.

A temporary ``.{name}.XXXXXX.tmp`` beside the target is written, flushed and fsynced, renamed
over the target (atomic on POSIX), and the directory is fsynced so that the rename itself is
durable. On any error the temporary is removed and the target is untouched.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO


def temporaries_of(path: str | os.PathLike) -> list[Path]:
    """Temporaries a killed writer may have left beside ``path`` (the target itself is intact)."""
    target = Path(path).expanduser()
    return sorted(target.parent.glob(f".{target.name}.*.tmp"))


def fsync_directory(directory: str | os.PathLike) -> None:
    """Make a rename in ``directory`` durable (best effort where the filesystem cannot)."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_file(path: str | os.PathLike, mode: str = "wb") -> Iterator[IO]:
    """``with atomic_file(p) as f: f.write(...)``: ``p`` is replaced only if the block succeeds.

    Parent directories are created."""
    if mode not in ("wb", "w"):
        raise ValueError(f"atomic_file writes whole files: mode 'wb' or 'w', got {mode!r}")
    target = Path(path).expanduser()
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    try:
        with os.fdopen(fd, mode) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    fsync_directory(target.parent)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    with atomic_file(path, "wb") as fh:
        fh.write(data)
    return Path(path).expanduser()


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    with atomic_file(path, "w") as fh:
        fh.write(text)
    return Path(path).expanduser()


def atomic_move(src: str | os.PathLike, dst: str | os.PathLike) -> Path:
    """Rename a finished file (same filesystem) over ``dst`` durably."""
    target = Path(dst).expanduser()
    os.replace(src, target)
    fsync_directory(target.parent)
    return target
