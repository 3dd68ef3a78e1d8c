"""The wheel a user installs: every package and asset of the checkout, under ``busuq.*`` only.

The editable install the tests otherwise run on imports straight from the checkout, so it
cannot notice a package or a data file that a wheel leaves out; this builds the wheel from a
copy of the checkout and compares its file list with the checkout's. ``.ci/check_wheel.sh``
then installs such a wheel into a fresh venv and runs the commands.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _source_files() -> list[str]:
    """Files of the checkout: tracked plus untracked-but-not-ignored (what a clone has)."""
    out = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard"],
                         cwd=ROOT, capture_output=True, text=True, check=True).stdout
    return sorted(f for f in out.splitlines() if (ROOT / f).is_file())


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> tuple[zipfile.ZipFile, list[str]]:
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    files = _source_files()
    for f in files:
        (src / f).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / f, src / f)
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-build-isolation",
                    "--no-deps", "-w", str(tmp / "dist"), str(src)], check=True,
                   capture_output=True)
    (whl,) = (tmp / "dist").glob("busuq-*.whl")
    with zipfile.ZipFile(whl) as zf:
        yield zf, files


def _mapping() -> dict[str, str]:
    with open(ROOT / "pyproject.toml", "rb") as fh:
        return tomllib.load(fh)["tool"]["setuptools"]["package-dir"]


@pytest.mark.slow
def test_wheel_has_every_module_and_asset_under_its_installed_name(wheel) -> None:
    zf, files = wheel
    names = set(zf.namelist())
    expected = set()
    for pkg, folder in _mapping().items():
        prefix = pkg.replace(".", "/")
        for f in files:
            if not f.startswith(folder + "/"):
                continue
            rel = f[len(folder) + 1:]
            if f.endswith((".py", ".c")) or folder == "assets":
                expected.add(f"{prefix}/{rel}")
    assert "busuq/commands/uq.py" in expected  # a sub-command module, found by package discovery
    assert any(n.startswith("busuq/assets/estimation/pretrained/") for n in expected)
    missing = sorted(expected - names)
    assert missing == []
    for module in ("_airspring", "_episode"):  # the force law, the episode core
        ext = [n for n in names if n.startswith(f"busuq/envs/{module}.") and n.endswith(".so")]
        assert len(ext) == 1, module


@pytest.mark.slow
def test_wheel_installs_nothing_outside_the_busuq_namespace(wheel) -> None:
    zf, _ = wheel
    tops = {n.split("/")[0] for n in zf.namelist()}
    dist_info = {t for t in tops if t.endswith(".dist-info")}
    assert tops - dist_info == {"busuq"}  # no bare envs/, uq/, estimation/, assets/
    (info,) = dist_info
    assert zf.read(f"{info}/top_level.txt").decode().split() == ["busuq"]
    entry = zf.read(f"{info}/entry_points.txt").decode()
    assert "busuq = busuq.cli:main" in entry
    # nothing of the checkout's build or test debris
    assert not [n for n in zf.namelist() if "__pycache__" in n or n.startswith("busuq/tests")]
