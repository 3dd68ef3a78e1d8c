"""The shared estimator interface: ``fit(logs) -> self``, ``predict(log) -> Estimate``."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from busuq.estimation.bus import NOMINAL, BusSpec
from busuq.estimation.logs import Log, Prepared, preprocess


@dataclass
class Estimate:
    """A mass estimate for one log.

    Attributes:
        mass_kg: estimated total mass in kg.
        method: estimator name (``"dnn"``, ``"rls"``, ``"ls"``, ``"paper-dnn"``).
        valid_s: seconds of valid driving used.
        uncertainty_kg: one-sigma uncertainty in kg.
        removed: samples removed per preprocessing rule.
        n_samples: samples in the log.
        source: the log's file name.
    """

    mass_kg: float
    method: str
    valid_s: float
    uncertainty_kg: float
    removed: dict[str, int] = field(default_factory=dict)
    n_samples: int = 0
    source: str = ""

    def to_dict(self) -> dict:
        """JSON-ready dict (the ``busuq estimate predict --json`` contract)."""
        return {
            "mass_kg": float(self.mass_kg),
            "method": self.method,
            "valid_s": float(self.valid_s),
            "uncertainty_kg": float(self.uncertainty_kg),
            "removed": {k: int(v) for k, v in self.removed.items()},
            "n_samples": int(self.n_samples),
            "source": self.source,
        }


class Estimator(Protocol):
    """What every estimator provides."""

    name: str

    def fit(self, logs: list[Log], masses_kg: np.ndarray | None = None) -> Estimator: ...

    def predict(self, log: Log | Prepared) -> Estimate: ...


def as_prepared(log: Log | Prepared, spec: BusSpec = NOMINAL) -> Prepared:
    """Preprocess a :class:`Log`; pass a :class:`Prepared` through."""
    return log if isinstance(log, Prepared) else preprocess(log, spec)


def labels_of(logs: list[Log | Prepared], masses_kg: np.ndarray | None) -> np.ndarray:
    """The labels to fit on: ``masses_kg`` or each log's ``mass_kg`` / mean mass timeline."""
    if masses_kg is not None:
        m = np.asarray(masses_kg, dtype=float)
        if m.shape != (len(logs),):
            raise ValueError(f"masses_kg has shape {m.shape}, expected ({len(logs)},)")
        return m
    out = []
    for lg in logs:
        mm = lg.label_kg if isinstance(lg, Prepared) else lg.true_mean_mass_kg()
        if mm is None:
            raise ValueError(
                f"{lg.source}: column mass_kg missing: calibration needs labelled logs"
            )
        out.append(mm)
    return np.asarray(out)
