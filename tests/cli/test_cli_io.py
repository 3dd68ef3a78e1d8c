"""The CLI at its edges: a reader that closes the pipe early, and output files it cannot write."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from busuq.cli import EXIT_BROKEN_PIPE, main


def _run_into_closed_pipe(argv: list[str]) -> subprocess.CompletedProcess:
    """Run ``python -m busuq ARGV`` with stdout a pipe whose reading end is already closed.

    The reader is gone before the command starts, so its first write to stdout fails with
    EPIPE every time (Python ignores SIGPIPE): the deterministic form of ``| head -1``.
    """
    read_fd, write_fd = os.pipe()
    os.close(read_fd)
    try:
        return subprocess.run([sys.executable, "-m", "busuq", *argv], stdout=write_fd,
                              stderr=subprocess.PIPE, text=True, timeout=300, check=False)
    finally:
        os.close(write_fd)


@pytest.mark.parametrize("argv, code", [
    (["model", "--mass-kg", "15000", "--json"], EXIT_BROKEN_PIPE),
    (["model", "--mass-kg", "15000"], EXIT_BROKEN_PIPE),
    # argparse's own printing ignores a failed write and exits 0: quiet as well
    (["--help"], 0),
    (["--version"], 0),
])
def test_a_closed_pipe_ends_quietly(argv, code) -> None:
    proc = _run_into_closed_pipe(argv)
    assert EXIT_BROKEN_PIPE == 141
    assert proc.returncode == code
    assert proc.stderr == ""  # no traceback, no "Exception ignored ... BrokenPipeError"


def test_a_pipe_read_to_the_end_gets_everything_and_exit_0() -> None:
    proc = subprocess.run([sys.executable, "-m", "busuq", "model", "--mass-kg", "15000",
                           "--json"], capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["mass_kg"] == 15000.0


def test_a_reader_that_stops_after_one_line_like_head(tmp_path) -> None:
    """``busuq simulate ... --json | head -1``: head exits after one line, busuq then stops."""
    script = (f"{sys.executable} -m busuq simulate --mass-kg 15000 --duration-s 0.2 --json "
              f"2>{tmp_path / 'err.txt'} | head -1; echo \"rc=${{PIPESTATUS[0]}}\"")
    proc = subprocess.run(["bash", "-c", script], capture_output=True, text=True, timeout=300,
                          check=False)
    first, rc = proc.stdout.splitlines()
    assert first == "{"
    # head may read everything before it exits (small output): 0; else the closed pipe: 141
    assert rc in ("rc=0", f"rc={EXIT_BROKEN_PIPE}")
    assert (tmp_path / "err.txt").read_text() == ""


@pytest.mark.parametrize("folder", ["/proc", "/sys"])
def test_unwritable_out_names_the_path_given_not_a_temporary_file(capsys, folder) -> None:
    target = f"{folder}/x.csv"
    code = main(["simulate", "--mass-kg", "15000", "--duration-s", "0.1", "--out", target])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert err.startswith("busuq simulate: error: ") and err.endswith(f"'{target}'")
    assert ".tmp" not in err and "\n" not in err
    assert not os.path.exists(target)


def test_read_only_file_system_error_is_one_line_exit_2(capsys, tmp_path, monkeypatch) -> None:
    """An OSError that is not a PermissionError (EROFS) is still one line naming the path."""
    import errno
    import tempfile

    def read_only(*args, **kwargs):
        raise OSError(errno.EROFS, os.strerror(errno.EROFS), kwargs.get("dir", "?"))

    monkeypatch.setattr(tempfile, "mkstemp", read_only)
    target = tmp_path / "run.csv"
    code = main(["simulate", "--mass-kg", "15000", "--duration-s", "0.1", "--out", str(target)])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert err == f"busuq simulate: error: [Errno {errno.EROFS}] Read-only file system: " \
                  f"'{target}'"
