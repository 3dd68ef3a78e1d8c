"""Check a design's linear predictions in the nonlinear MuJoCo model on random roads.

For ``n`` masses drawn from the problem's (truncated) distribution, every design is
simulated with the nonlinear 7-DOF model (:func:`busuq.envs.simulate.simulate`, the
polytropic springs in C) on an ISO 8608 road of its own per mass: independent left and
right tracks of the problem's class, synthesised over the problem's frequency band at its
speed, one period of ``window_s`` seconds after ``settle_s`` seconds of fade-in. The same
roads serve every design (common random numbers). From each run: the W_k-weighted RMS of
the CG acceleration, the RMS deflection and dynamic wheel load of every corner over the
window. The linear model gives the same quantities at the same masses
(:func:`busuq.design.spectral.responses`). Both sets of per-mass values are reduced to the
:data:`~busuq.design.problem.STATISTICS` the same way (sample mean and standard deviation
over the ``n`` masses, worst values over them).

The runs are batched (``batch`` masses per native call) and optionally spread over Dask
(``workers`` local processes or a ``scheduler`` address); the numbers do not depend on how.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from busuq.design.problem import Problem
from busuq.design.spectral import RoadSpectrum, responses
from busuq.envs.params import BusParams
from busuq.validation import check_count, check_number

__all__ = ["reduce_statistics", "simulate_rms", "verify"]


def simulate_rms(params: BusParams, masses_kg: NDArray, seeds: NDArray, *, iso_class: str,
                 speed_mps: float, band_hz: tuple[float, float], window_s: float,
                 settle_s: float, nthread: int | None = None) -> dict[str, NDArray]:
    """Nonlinear RMS responses of one design at ``masses_kg``, one road per mass.

    Returns:
        ``{"wk_rms_mps2": (n,), "deflection_rms_m": (n, 4), "wheel_load_rms_n": (n, 4)}``
        over the window ``[settle_s, settle_s + window_s]``.
    """
    from busuq.envs.iso2631 import wk_filter
    from busuq.envs.roads import iso8608_roads
    from busuq.envs.simulate import simulate

    v = float(speed_mps)
    f1, f2 = band_hz
    roads = iso8608_roads([iso_class] * len(masses_kg), speeds_mps=[v] * len(masses_kg),
                          seeds=[int(s) for s in seeds], wheelbase_m=params.wheelbase_m,
                          length_m=v * window_s, band_cpm=(f1 / v, f2 / v),
                          tracks="independent")
    res = simulate(np.asarray(masses_kg, float), roads, settle_s + window_s, params=params,
                   channels=["cg_accel_mps2", "deflection_m", "wheel_load_n"],
                   nthread=nthread)
    fs = 1.0 / res.dt_s
    k0 = int(round(settle_s * fs))
    k1 = k0 + int(round(window_s * fs))
    aw = wk_filter(res["cg_accel_mps2"], fs)[:, k0:k1]
    d = res["deflection_m"][:, k0:k1]
    fd = res["wheel_load_n"][:, k0:k1]
    return {"wk_rms_mps2": np.sqrt(np.mean(aw**2, axis=1)),
            "deflection_rms_m": np.sqrt(np.mean(d**2, axis=1)),
            "wheel_load_rms_n": np.sqrt(np.mean(fd**2, axis=1))}


def reduce_statistics(problem: Problem, wk: NDArray, deflection: NDArray, wheel_load: NDArray,
                      static_height: NDArray, gauge_pressure: NDArray,
                      static_wheel_load: NDArray) -> dict[str, float]:
    """The :data:`~busuq.design.problem.STATISTICS` of per-mass values of sampled masses."""
    lim = problem.limits
    mean, std = float(np.mean(wk)), float(np.std(wk))
    if problem.measure == "mean":
        obj = mean
    elif problem.measure == "mean+kstd":
        obj = mean + problem.k * std
    else:
        obj = float(np.quantile(wk, problem.quantile))
    room = static_height - lim.bump_stop_m
    with np.errstate(divide="ignore"):
        travel = np.where(room > 0, 3.0 * deflection / np.maximum(room, 1e-300), np.inf)
    return {
        "wk_rms_mean_mps2": mean, "wk_rms_std_mps2": std, "objective": obj,
        "dlc_worst": float(np.max(wheel_load / static_wheel_load)),
        "static_height_min_m": float(np.min(static_height)),
        "static_height_max_m": float(np.max(static_height)),
        "travel_ratio_max": float(np.max(travel)),
        "gauge_pressure_max_pa": float(np.max(gauge_pressure)),
    }


def verify(problem: Problem, designs: Mapping[str, BusParams], n: int, *, seed: int = 0,
           iso_class: str | None = None, window_s: float = 100.0, settle_s: float = 5.0,
           batch: int = 8, workers: int | None = None, scheduler: str | None = None,
           progress: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    """Nonlinear simulation against the linear prediction for ``n`` sampled masses.

    Args:
        problem: the problem (distribution, road speed and band, measure, limits).
        designs: name -> parameters, e.g. ``{"optimum": ..., "baseline": ...}``.
        n: masses sampled from the distribution (1-10,000).
        seed: seed of the masses and of the roads.
        iso_class: ISO 8608 class of the roads (default: the problem's); the linear
            prediction uses the same class (its ``G_d(n0)``).
        window_s: RMS window and road period, s, at least ``10 / f1`` (ten periods of the
            band's lowest frequency; 100 s for the default 0.1 Hz).
        settle_s: fade-in and filter settling time before the window, s.
        batch: masses per native batch call.
        workers: run the batches on a local Dask cluster of this many processes.
        scheduler: or on an existing Dask scheduler ``tcp://host:port``.
        progress: called as ``progress(done, total)`` after each batch.

    Returns:
        ``{name: {"linear": stats, "nonlinear": stats, "relative_difference": {...}},
        "masses_kg": [...], "settings": {...}}``.
    """
    n = check_count("n", n, 1, 10_000)
    batch = check_count("batch", batch, 1, 10_000)
    f1, f2 = problem.road.band_hz
    check_number("settle_s", settle_s, "s", 0.0, 600.0)
    check_number("window_s", window_s, "s", 10.0 / f1, 3600.0)
    if workers is not None:
        check_count("workers", workers, 1, 256)
    if scheduler is not None and not str(scheduler).startswith(("tcp://", "inproc://")):
        raise ValueError(f"scheduler={scheduler!r} is not an address like tcp://host:port")
    iso = iso_class or problem.road.iso_class
    # the linear prediction on the roads that are simulated: the class's G_d(n0)
    lin_road = RoadSpectrum(iso_class=iso, speed_mps=problem.road.speed_mps,
                            band_hz=tuple(problem.road.band_hz))
    rng = np.random.default_rng(seed)
    masses = np.asarray(problem.distribution.sample(n, rng), dtype=float)
    seeds = np.random.SeedSequence(seed).spawn(1)[0].generate_state(n, dtype=np.uint32)
    spec = {"iso_class": iso, "speed_mps": problem.road.speed_mps,
            "band_hz": tuple(problem.road.band_hz), "window_s": float(window_s),
            "settle_s": float(settle_s)}
    tasks = [(name, i, min(i + batch, n)) for name in designs for i in range(0, n, batch)]
    results: dict[tuple[str, int], dict[str, NDArray]] = {}
    if workers is None and scheduler is None:
        for j, (name, a, b) in enumerate(tasks):
            results[(name, a)] = simulate_rms(designs[name], masses[a:b], seeds[a:b], **spec)
            if progress:
                progress(j + 1, len(tasks))
    else:
        from distributed import Client, LocalCluster

        cluster = None
        if scheduler is not None:
            client = Client(scheduler)
        else:
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   host="127.0.0.1", dashboard_address=None)
            client = Client(cluster)
        try:
            futs = {(name, a): client.submit(simulate_rms, designs[name], masses[a:b],
                                             seeds[a:b], nthread=1, pure=False, **spec)
                    for name, a, b in tasks}
            for j, (key, fut) in enumerate(futs.items()):
                results[key] = fut.result()
                if progress:
                    progress(j + 1, len(tasks))
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    out: dict[str, Any] = {}
    for name, params in designs.items():
        parts = [results[(name, a)] for _, a, _ in [t for t in tasks if t[0] == name]]
        nl = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
        lin = responses(params, masses, lin_road)
        common = {"static_height": lin.static_height_m, "gauge_pressure": lin.gauge_pressure_pa,
                  "static_wheel_load": lin.static_wheel_load_n}
        s_lin = reduce_statistics(problem, lin.wk_rms_mps2, lin.deflection_rms_m,
                                  lin.wheel_load_rms_n, **common)
        s_nl = reduce_statistics(problem, nl["wk_rms_mps2"], nl["deflection_rms_m"],
                                 nl["wheel_load_rms_n"], **common)
        rel = {k: (s_nl[k] / s_lin[k] - 1.0 if s_lin[k] != 0 and math.isfinite(s_lin[k])
                   and math.isfinite(s_nl[k]) else None) for k in s_lin}
        per_mass = {"wk_rms_linear_mps2": lin.wk_rms_mps2.tolist(),
                    "wk_rms_nonlinear_mps2": nl["wk_rms_mps2"].tolist()}
        out[name] = {"linear": s_lin, "nonlinear": s_nl, "relative_difference": rel,
                     "per_mass": per_mass}
    out["masses_kg"] = masses.tolist()
    out["settings"] = {"n": n, "seed": seed, **spec, "band_hz": list(spec["band_hz"])}
    return out
