"""A training run's output folder: what it holds, and the checks before a run writes it.

Both trainers (:func:`busuq.training.train`, SB3; :func:`busuq.distillation.distill`, the
learned policies) write their run into one folder: ``config.json``, the model
(``model.zip`` or ``policy.pt``), ``progress.csv`` and ``checkpoints/``. A new run refuses a
folder that holds one (it would replace a finished run without being asked), unless it
resumes it or is told to overwrite it.
"""

from __future__ import annotations

import shutil
from pathlib import Path

from busuq.utils.atomic import check_writable

__all__ = ["RUN_FILES", "clear_run_folder", "prepare_run_folder", "run_files"]

#: What a training run writes into its folder (either trainer).
RUN_FILES = ("config.json", "model.zip", "policy.pt", "progress.csv", "checkpoints")

_NAMES = {"out": "out", "resume": "resume=True", "overwrite": "overwrite=True"}


def run_files(out: str | Path) -> list[str]:
    """The entries of :data:`RUN_FILES` that exist in ``out``."""
    p = Path(out)
    return [name for name in RUN_FILES if (p / name).exists()]


def prepare_run_folder(out: str | Path, *, resume: bool, overwrite: bool,
                       names: dict[str, str] | None = None) -> Path:
    """Check, before any work, that a run may write into ``out``; nothing is changed.

    Args:
        out: the run's folder.
        resume: the run continues the one in ``out``.
        overwrite: the run replaces the one in ``out`` (:func:`clear_run_folder`, once the
            new run's arguments are checked).
        names: how the message names ``out``, ``resume`` and ``overwrite`` (the CLI:
            ``--out``, ``--resume``, ``--overwrite``).

    Raises:
        ValueError: ``out`` is a file or not writable; ``resume`` and ``overwrite`` are
            both set; ``out`` holds a run and neither is set.
    """
    n = {**_NAMES, **(names or {})}
    check_writable(out, n["out"], folder=True)
    if resume and overwrite:
        raise ValueError(f"{n['resume']} and {n['overwrite']} exclude each other")
    found = run_files(out)
    if found and not (resume or overwrite):
        raise ValueError(f"{n['out']} {out}: holds a training run ({', '.join(found)}); "
                         f"{n['resume']} continues it, {n['overwrite']} replaces it")
    return Path(out)


def clear_run_folder(out: str | Path) -> list[str]:
    """Remove a run's files (:data:`RUN_FILES`) from ``out``, nothing else; returns their
    names."""
    p = Path(out)
    found = run_files(p)
    for name in found:
        target = p / name
        if target.is_dir() and not target.is_symlink():
            shutil.rmtree(target)
        else:
            target.unlink()
    return found
