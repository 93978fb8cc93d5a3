"""The one atomic writer: all or nothing, temporaries cleaned up, directories created."""

from __future__ import annotations

import pytest

from gamma_loc.atomic_write import (
    atomic_file,
    atomic_move,
    atomic_write_bytes,
    atomic_write_text,
    temporaries_of,
)


def test_write_replaces_whole_file(tmp_path):
    target = tmp_path / "sub" / "dir" / "map.npz"
    atomic_write_bytes(target, b"first")
    atomic_write_bytes(target, b"second")
    assert target.read_bytes() == b"second"
    assert temporaries_of(target) == []


def test_failure_leaves_the_old_file_and_no_temporary(tmp_path):
    target = tmp_path / "history.json"
    atomic_write_text(target, "old")
    with pytest.raises(RuntimeError), atomic_file(target, "w") as fh:
        fh.write("half of the new")
        raise RuntimeError("killed mid-write")
    assert target.read_text() == "old"
    assert temporaries_of(target) == []


def test_temporaries_are_found_and_mode_is_checked(tmp_path):
    target = tmp_path / "a.json"
    (tmp_path / ".a.json.x1y2.tmp").write_text("left by a killed writer")
    assert [p.name for p in temporaries_of(target)] == [".a.json.x1y2.tmp"]
    with pytest.raises(ValueError, match="whole files"), atomic_file(target, "a"):
        pass


def test_move(tmp_path):
    src = tmp_path / "scratch.mcap"
    src.write_bytes(b"bag")
    out = atomic_move(src, tmp_path / "run.mcap")
    assert out.read_bytes() == b"bag" and not src.exists()
