"""Shipped data for busuq: MJCF models, presets, fleet mass distributions, trained models.

The folder ``assets/`` at the repository root installs as ``busuq.assets``; use
:func:`path` to locate a file inside it, whether busuq runs from a checkout or a wheel.
"""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parent


def path(*parts: str) -> Path:
    """Return the path of a shipped asset, e.g. ``path("distributions", "real.json")``.

    Raises:
        FileNotFoundError: if the asset does not exist (names the path looked for).
    """
    p = ROOT.joinpath(*parts)
    if not p.exists():
        raise FileNotFoundError(f"busuq asset not found: {p}")
    return p
