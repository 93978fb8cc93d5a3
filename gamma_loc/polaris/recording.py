"""Recording files: the raw list-mode stream bytes, ``.plm`` or gzip-compressed ``.plm.gz``.

Compression is chosen by the ``.gz`` suffix when writing and by the gzip magic bytes when reading
(so a misnamed file still reads). Every problem with a file raises :class:`RecordingError`, whose
message names the file; it is an ``InputError``, so the ``gamma-loc`` command reports it as one
line with exit code 2.
"""

from __future__ import annotations

import gzip
import os
import zlib
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from gamma_loc.atomic_write import atomic_file
from gamma_loc.errors import InputError
from gamma_loc.listmode import HIT_DTYPE
from gamma_loc.polaris.codec import DecoderConfig, DecoderStats, StreamDecoder, encode_hits

GZIP_MAGIC = b"\x1f\x8b"
SUFFIXES = (".plm", ".plm.gz")
CHUNK_BYTES = 1 << 20


class RecordingError(InputError):
    """A recording that cannot be read or written; the message starts with the path."""


def _is_gzip_name(path: Path) -> bool:
    return path.name.endswith(".gz")


def write_recording(path: str | os.PathLike, hits_or_bytes: np.ndarray | bytes) -> int:
    """Write hits (HIT_DTYPE, encoded here) or raw stream bytes; returns the bytes written.

    Written with :func:`gamma_loc.atomic_write.atomic_file`: readers never see half a file, and
    a crash leaves the old one.
    """
    path = Path(path)
    if isinstance(hits_or_bytes, np.ndarray):
        if hits_or_bytes.dtype != HIT_DTYPE:
            raise RecordingError(path, f"expected HIT_DTYPE hits, got dtype {hits_or_bytes.dtype}")
        try:
            data = encode_hits(hits_or_bytes)
        except ValueError as err:
            raise RecordingError(path, f"cannot encode hits: {err}") from err
    elif isinstance(hits_or_bytes, bytes | bytearray | memoryview):
        data = bytes(hits_or_bytes)
    else:
        raise RecordingError(path, f"expected hits or bytes, got {type(hits_or_bytes).__name__}")
    if not path.parent.is_dir():  # the atomic writer would create it: a typo must not
        raise RecordingError(path, f"cannot write: no such directory {str(path.parent)!r}")
    try:
        with atomic_file(path, "wb") as f:
            if _is_gzip_name(path):
                # the name in the gzip header is the target's, not the temporary's
                with gzip.GzipFile(path.name, "wb", compresslevel=6, fileobj=f) as z:
                    z.write(data)
            else:
                f.write(data)
    except OSError as err:
        raise RecordingError(path, f"cannot write: {err.strerror or err}") from err
    return len(data)


def _open(path: Path):
    if not path.exists():
        raise RecordingError(path, "no such file")
    if path.is_dir():
        raise RecordingError(path, "is a directory, expected a .plm or .plm.gz recording")
    try:
        f = open(path, "rb")  # noqa: SIM115 - returned to the caller, closed there
    except OSError as err:
        raise RecordingError(path, f"cannot open: {err.strerror or err}") from err
    magic = f.read(2)
    f.seek(0)
    if magic == GZIP_MAGIC:
        return gzip.GzipFile(fileobj=f, mode="rb"), f
    if _is_gzip_name(path) and magic:
        f.close()
        raise RecordingError(path, "named .gz but is not gzip-compressed")
    return f, f


def iter_recording(path: str | os.PathLike, chunk_bytes: int = CHUNK_BYTES) -> Iterator[bytes]:
    """Yield the stream bytes of a recording in chunks (decompressing on the fly)."""
    path = Path(path)
    stream, raw = _open(path)
    try:
        while True:
            try:
                chunk = stream.read(chunk_bytes)
            except (OSError, EOFError, zlib.error) as err:
                raise RecordingError(path, f"corrupt gzip data: {err}") from err
            if not chunk:
                return
            yield chunk
    finally:
        stream.close()
        raw.close()


def read_recording(path: str | os.PathLike) -> bytes:
    """All stream bytes of a recording."""
    return b"".join(iter_recording(path))


def load_hits(
    path: str | os.PathLike, config: DecoderConfig | None = None
) -> tuple[np.ndarray, DecoderStats]:
    """Decode a whole recording: (hits, decoder stats).

    Raises :class:`RecordingError` for an empty file or one in which no valid record was found
    (a wrong file, not a list-mode recording).
    """
    path = Path(path)
    decoder = StreamDecoder(config)
    parts = [decoder.feed(chunk) for chunk in iter_recording(path)]
    parts.append(decoder.flush())
    stats = decoder.stats
    if stats.bytes_in == 0:
        raise RecordingError(path, "empty recording")
    if stats.records == 0:
        raise RecordingError(
            path, f"no valid list-mode record in {stats.bytes_in} bytes (not a Polaris stream?)"
        )
    parts = [p for p in parts if p.size]
    hits = np.concatenate(parts) if parts else np.zeros(0, HIT_DTYPE)
    return hits, stats
