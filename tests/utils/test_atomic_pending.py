"""busuq.utils.atomic.PendingFile: an atomic file committed or discarded in a later call."""

from __future__ import annotations

import os
import stat

import pytest

from busuq.utils.atomic import PendingFile


def test_commit_renames_with_the_usual_permissions(tmp_path) -> None:
    target = tmp_path / "x.bin"
    target.write_bytes(b"old")
    pending = PendingFile(target)
    assert pending.tmp.parent == tmp_path and pending.tmp.name.startswith(".x.bin.")
    pending.tmp.write_bytes(b"new")
    assert target.read_bytes() == b"old"  # nothing replaced before the commit
    pending.commit()
    pending.commit()  # once
    assert target.read_bytes() == b"new" and os.listdir(tmp_path) == ["x.bin"]
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(target.stat().st_mode) == 0o666 & ~umask


def test_discard_leaves_the_old_file_and_no_temporary(tmp_path) -> None:
    target = tmp_path / "x.bin"
    target.write_bytes(b"old")
    pending = PendingFile(target)
    pending.tmp.write_bytes(b"half")
    pending.discard()
    pending.commit()  # after a discard: nothing
    assert target.read_bytes() == b"old" and os.listdir(tmp_path) == ["x.bin"]


def test_an_unwritable_folder_names_the_path_given() -> None:
    # /proc refuses new files even to root
    with pytest.raises(OSError) as err:
        PendingFile("/proc/x.rrd")
    assert err.value.filename == "/proc/x.rrd"
