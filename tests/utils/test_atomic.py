"""busuq.utils.atomic: a failed write leaves neither a partial target nor a temporary file."""

from __future__ import annotations

import pytest

from busuq.utils.atomic import atomic_open, atomic_path


def test_success_replaces_and_failure_keeps_the_old_file(tmp_path) -> None:
    target = tmp_path / "sub" / "a.txt"
    with atomic_open(target) as fh:
        fh.write("first")
    assert target.read_text() == "first"
    with pytest.raises(RuntimeError), atomic_open(target) as fh:
        fh.write("half")
        raise RuntimeError("boom")
    assert target.read_text() == "first"
    assert sorted(p.name for p in target.parent.iterdir()) == ["a.txt"]


def test_atomic_path_for_writers_that_take_a_name(tmp_path) -> None:
    target = tmp_path / "b.bin"
    with atomic_path(target, suffix=".bin") as tmp:
        assert tmp.parent == tmp_path and tmp.suffix == ".bin" and not target.exists()
        tmp.write_bytes(b"\x00\x01")
    assert target.read_bytes() == b"\x00\x01"
    with pytest.raises(ValueError, match="mode='a'"), atomic_open(target, "a"):
        pass


def test_written_file_has_the_umask_permissions_not_a_temp_files(tmp_path) -> None:
    import os

    old = os.umask(0o027)
    try:
        target = tmp_path / "report.json"
        with atomic_open(target) as fh:
            fh.write("{}")
        assert target.stat().st_mode & 0o777 == 0o640
        with atomic_path(tmp_path / "fig.png") as p:
            p.write_bytes(b"x")
        assert (tmp_path / "fig.png").stat().st_mode & 0o777 == 0o640
    finally:
        os.umask(old)


def test_errors_name_the_path_given_not_the_temporary_file(tmp_path, monkeypatch) -> None:
    import errno
    import os

    target = tmp_path / "out.csv"

    def cross_device(src, dst):  # what os.replace raises: both names
        raise OSError(errno.EXDEV, os.strerror(errno.EXDEV), src, None, dst)

    monkeypatch.setattr(os, "replace", cross_device)
    with pytest.raises(OSError) as info, atomic_open(target) as fh:
        fh.write("x")
    assert info.value.errno == errno.EXDEV and info.value.filename == str(target)
    assert info.value.filename2 is None and ".tmp" not in str(info.value)
    assert list(tmp_path.iterdir()) == []  # the temporary file is gone
    monkeypatch.undo()

    def disk_full(self, data):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    with pytest.raises(OSError) as info, atomic_path(target) as tmp:
        monkeypatch.setattr(type(tmp), "write_bytes", disk_full)
        tmp.write_bytes(b"x")
    monkeypatch.undo()
    assert info.value.errno == errno.ENOSPC and info.value.filename == str(target)
    assert list(tmp_path.iterdir()) == []


def test_an_error_about_another_file_is_left_alone(tmp_path) -> None:
    missing = tmp_path / "input.txt"
    with pytest.raises(FileNotFoundError) as info, atomic_open(tmp_path / "out.txt") as fh:
        fh.write(missing.read_text())
    assert info.value.filename == str(missing)
    with pytest.raises(ConnectionResetError) as info, atomic_open(tmp_path / "out.txt"):
        raise ConnectionResetError("peer gone")  # names no file, is no write failure
    assert info.value.filename is None and str(info.value) == "peer gone"
    assert list(tmp_path.iterdir()) == []


def test_write_files_writes_all_or_nothing(tmp_path) -> None:
    import errno
    import os

    from busuq.utils.atomic import write_files, write_json, write_text

    out = tmp_path / "report"
    out.mkdir()
    (out / "a.txt").write_text("old")

    def text(content):
        return lambda path: path.write_text(content)

    def failing(path):
        path.write_text("half")
        raise RuntimeError("figure failed")

    with pytest.raises(RuntimeError, match="figure failed"):
        write_files(out, {"a.txt": text("new"), "b.txt": failing})
    assert sorted(p.name for p in out.iterdir()) == ["a.txt"]  # no stage, no b.txt
    assert (out / "a.txt").read_text() == "old"

    def disk_full(path):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))

    with pytest.raises(OSError) as info:
        write_files(out, {"c.png": disk_full})
    assert info.value.filename == str(out / "c.png")
    old = os.umask(0o027)
    try:
        assert write_files(out, {"a.txt": text("new"), "b.txt": text("b")}) == ["a.txt", "b.txt"]
    finally:
        os.umask(old)
    assert (out / "a.txt").read_text() == "new" and (out / "b.txt").read_text() == "b"
    assert (out / "b.txt").stat().st_mode & 0o777 == 0o640
    assert sorted(p.name for p in out.iterdir()) == ["a.txt", "b.txt"]
    with pytest.raises(ValueError, match="plain file name"):
        write_files(out, {"sub/x.txt": text("x")})
    write_json(out / "d.json", {"x": [1, 2]})
    assert (out / "d.json").read_text() == '{\n  "x": [\n    1,\n    2\n  ]\n}\n'
    with pytest.raises(ValueError):
        write_json(out / "e.json", {"x": float("nan")})
    assert not (out / "e.json").exists()
    assert write_text(out / "f.txt", "é").read_text(encoding="utf-8") == "é"


# ----------------------------------------------------------------- JSON types, one way
def test_jsonable_gives_json_types_and_treats_non_finite_values_as_asked():
    import json

    import numpy as np

    from busuq.utils.atomic import jsonable

    obj = {"a": np.arange(3), 2: (np.float32(0.25), np.bool_(False), np.int64(7)),
           "nested": [{"x": np.float64("nan")}, float("inf")], "s": "text", "n": None}
    out = jsonable(obj)
    assert out == {"a": [0, 1, 2], "2": [0.25, False, 7],
                   "nested": [{"x": None}, None], "s": "text", "n": None}
    assert type(out["2"][1]) is bool and type(out["2"][2]) is int
    json.dumps(out, allow_nan=False)  # strict JSON
    with pytest.raises(ValueError, match=r"nan at \['nested'\]\[0\]\['x'\]"):
        jsonable(obj, non_finite="raise")
    assert jsonable({"ok": np.ones(2)}, non_finite="raise") == {"ok": [1.0, 1.0]}
    with pytest.raises(ValueError, match="non_finite='zero'"):
        jsonable(1.0, non_finite="zero")


def test_the_benchmark_refuses_a_non_finite_metric_and_the_paper_study_writes_null():
    import numpy as np

    from busuq.studies.benchmark import _jsonable as bench
    from busuq.studies.paper_study import _jsonable as paper

    with pytest.raises(ValueError, match="non-finite"):
        bench({"row": {"wk": np.float64("nan")}})
    assert paper({"mmr": np.float64("inf")}) == {"mmr": None}


def test_write_npz_writes_the_path_given_and_nothing_else(tmp_path):
    import numpy as np

    from busuq.utils.atomic import write_npz

    path = tmp_path / "map.bin"  # no .npz suffix: NumPy would append one to a file name
    assert write_npz(path, a=np.arange(3), b=np.array("text")) == path
    with np.load(path, allow_pickle=False) as z:
        assert list(z["a"]) == [0, 1, 2] and str(z["b"]) == "text"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["map.bin"]
