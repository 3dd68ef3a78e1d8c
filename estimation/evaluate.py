"""Evaluation harness: simulated fleets, error metrics and the Table-2 analogue."""

from __future__ import annotations

import numpy as np

from busuq.estimation.bus import BusVariation
from busuq.estimation.logs import Log, crop, preprocess
from busuq.estimation.simulate import random_fleet, simulate_batch


def simulate_fleet(
    seed: int,
    n: int,
    *,
    mode: str = "road",
    vary: bool = True,
    duration_s: float | None = None,
    rate_hz: float | None = None,
    variation: BusVariation | None = None,
    masses_kg: np.ndarray | None = None,
    batch: int = 100,
) -> list[Log]:
    """Simulate ``n`` logs (deterministic per seed).

    Args:
        seed: seed of everything.
        n: number of logs.
        mode: ``"road"`` (10 Hz, 30 min default) or ``"telematics"`` (1 Hz, 45 min default).
        vary: draw per-bus variations and per-log conditions (False: nominal spec).
        duration_s: log length in s.
        rate_hz: logging rate in Hz.
        variation: one fixed bus for all logs (conditions still vary when ``vary``).
        masses_kg: (n,) masses (default uniform 12,000-20,000 kg).
        batch: logs integrated together.
    """
    rng = np.random.default_rng(seed)
    duration_s = duration_s or (1800.0 if mode == "road" else 2700.0)
    rate_hz = rate_hz or (10.0 if mode == "road" else 1.0)
    m, var, cond = random_fleet(n, rng, vary=vary)
    if masses_kg is not None:
        m = np.asarray(masses_kg, float)
    if variation is not None:
        var = [variation] * n
    if mode == "telematics":  # initial loads: most trips start lighter than the mean
        m = np.clip(m - 1500.0, 12_200.0, 20_000.0) if masses_kg is None else m
    out: list[Log] = []
    for s in range(0, n, batch):
        res = simulate_batch(
            m[s : s + batch],
            rng,
            duration_s=duration_s,
            rate_hz=rate_hz,
            mode=mode,
            variations=var[s : s + batch],
            conditions=cond[s : s + batch],
        )
        for i, lg in enumerate(res.logs):
            lg.source = f"{mode}-seed{seed}-{s + i:04d}"
        out.extend(res.logs)
    return out


def random_crops(
    logs: list[Log],
    rng: np.random.Generator | int,
    *,
    per_log: int = 2,
    min_s: float = 480.0,
    max_s: float = 1500.0,
) -> list[Log]:
    """Random contiguous crops of each log (length uniform in [min_s, max_s] s)."""
    rng = np.random.default_rng(rng)
    out = []
    for lg in logs:
        period = float(np.median(np.diff(lg.time_s)))
        n = len(lg)
        for _ in range(per_log):
            k = int(rng.uniform(min_s, max_s) / period)
            if k >= n - 1:
                continue
            s = int(rng.integers(0, n - k))
            out.append(crop(lg, s, s + k))
    return out


def error_stats(est_kg: np.ndarray, true_kg: np.ndarray) -> dict[str, float]:
    """``mean_abs_pct``, ``max_abs_pct``, ``bias_pct``, ``rms_pct`` of the relative errors."""
    e = 100.0 * (np.asarray(est_kg, float) / np.asarray(true_kg, float) - 1.0)
    return {
        "mean_abs_pct": float(np.mean(np.abs(e))),
        "max_abs_pct": float(np.max(np.abs(e))),
        "bias_pct": float(np.mean(e)),
        "rms_pct": float(np.sqrt(np.mean(e**2))),
        "n": int(e.size),
    }


def evaluate_methods(model, logs: list[Log], methods=("dnn", "rls")) -> dict[str, dict]:
    """Error statistics of each method on labelled logs (truth: the time-weighted mean)."""
    preps = [preprocess(lg, model.spec) for lg in logs]
    truth = np.array([p.label_kg for p in preps])
    return {
        m: error_stats(np.array([model.predict(p, m).mass_kg for p in preps]), truth)
        for m in methods
    }


def table2(model, logs: list[Log], methods=("dnn", "rls")) -> dict:
    """The Table-2 analogue: per log the true mass, each method's estimate and relative error.

    Returns:
        ``{"rows": [{"source", "true_mass_kg", "<m>_kg", "<m>_error_pct", ...}], "summary":
        {method: error_stats}}``; logs are sorted by true mass.
    """
    preps = sorted((preprocess(lg, model.spec) for lg in logs), key=lambda p: p.label_kg or 0.0)
    rows = []
    for p in preps:
        if p.label_kg is None:
            raise ValueError(f"{p.source}: column mass_kg missing: the table needs labelled logs")
        row = {"source": p.source, "true_mass_kg": p.label_kg}
        for m in methods:
            est = model.predict(p, m).mass_kg
            row[f"{m}_kg"] = est
            row[f"{m}_error_pct"] = 100.0 * (est / p.label_kg - 1.0)
        rows.append(row)
    truth = np.array([r["true_mass_kg"] for r in rows])
    summary = {m: error_stats(np.array([r[f"{m}_kg"] for r in rows]), truth) for m in methods}
    return {"rows": rows, "summary": summary}


def table2_markdown(tab: dict) -> str:
    """Render :func:`table2` output as a Markdown table."""
    methods = list(tab["summary"])
    head = (
        "| log | true mass (kg) | "
        + " | ".join(f"{m} (kg)" for m in methods)
        + " | "
        + " | ".join(f"{m} error" for m in methods)
        + " |"
    )
    sep = "|" + "---|" * (2 + 2 * len(methods))
    lines = [head, sep]
    for r in tab["rows"]:
        lines.append(
            f"| {r['source']} | {r['true_mass_kg']:,.0f} | "
            + " | ".join(f"{r[f'{m}_kg']:,.0f}" for m in methods)
            + " | "
            + " | ".join(f"{r[f'{m}_error_pct']:+.2f} %" for m in methods)
            + " |"
        )
    for stat in ("mean_abs_pct", "max_abs_pct"):
        lines.append(
            f"| **{stat}** | | "
            + " | " * len(methods)
            + " | ".join(f"{tab['summary'][m][stat]:.2f} %" for m in methods)
            + " |"
        )
    return "\n".join(lines)
