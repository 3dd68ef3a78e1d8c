"""Check a design's linear predictions in the nonlinear MuJoCo model on random roads.

For ``n`` masses drawn from the problem's (truncated) distribution, every design is
simulated with the nonlinear 7-DOF model (:func:`busuq.envs.simulate.simulate`, the
polytropic springs in C) on an ISO 8608 road of its own per mass: independent left and
right tracks of the problem's class, synthesised over the problem's frequency band at its
speed, one period of ``window_s`` seconds after ``settle_s`` seconds of fade-in. The same
roads serve every design (common random numbers). From each run: the W_k-weighted RMS of
the CG acceleration, the RMS deflection and dynamic wheel load of every corner over the
window. The linear model gives the same quantities at the same masses
(:func:`busuq.design.spectral.responses`). Both sets of per-mass values are
:class:`~busuq.design.spectral.Responses` (the nonlinear one with the linear model's static
state) and reduce to the problem's statistics the same way
(:func:`busuq.design.evaluation.statistics`: the constraint table's worst values over the
``n`` masses; the robust objective from the sample mean, standard deviation or quantile).

The runs are batched (``batch`` masses per native call) and optionally spread over Dask
(``workers`` local processes or a ``scheduler`` address, :func:`busuq.uq.dask_client`); the
numbers do not depend on how.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from busuq.design.evaluation import robust_objective, statistics
from busuq.design.problem import Problem
from busuq.design.spectral import Responses, RoadSpectrum, responses
from busuq.envs.params import BusParams
from busuq.uq.campaign import check_dask, dask_client
from busuq.utils.validation import check_count, check_number

__all__ = ["DesignCheck", "VerifyResult", "sampled_statistics", "simulate_rms", "verify"]


def simulate_rms(params: BusParams, masses_kg: NDArray, seeds: NDArray, *, iso_class: str,
                 speed_mps: float, band_hz: tuple[float, float], window_s: float,
                 settle_s: float, nthread: int | None = None) -> dict[str, NDArray]:
    """Nonlinear RMS responses of one design at ``masses_kg``, one road per mass.

    Returns:
        ``{"wk_rms_mps2": (n,), "accel_rms_mps2": (n,), "deflection_rms_m": (n, 4),
        "wheel_load_rms_n": (n, 4)}`` over the window ``[settle_s, settle_s + window_s]``.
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
    acc = res["cg_accel_mps2"]
    aw = wk_filter(acc, fs)[:, k0:k1]
    d = res["deflection_m"][:, k0:k1]
    fd = res["wheel_load_n"][:, k0:k1]
    return {"wk_rms_mps2": np.sqrt(np.mean(aw**2, axis=1)),
            "accel_rms_mps2": np.sqrt(np.mean(acc[:, k0:k1] ** 2, axis=1)),
            "deflection_rms_m": np.sqrt(np.mean(d**2, axis=1)),
            "wheel_load_rms_n": np.sqrt(np.mean(fd**2, axis=1))}


def sampled_statistics(problem: Problem, r: Responses) -> dict[str, float]:
    """The problem's statistics of responses at sampled masses (equal weights): the sample
    mean and standard deviation of the comfort, the robust objective from them (or the
    sample quantile), every constraint's worst value over the masses."""
    wk = r.wk_rms_mps2
    mean, std = float(np.mean(wk)), float(np.std(wk))
    obj = robust_objective(problem, mean, std, lambda q: float(np.quantile(wk, q)))
    return statistics(problem, mean, std, obj, r)


@dataclass(frozen=True)
class DesignCheck:
    """One design's nonlinear check.

    Attributes:
        linear, nonlinear: the statistics of each model at the sampled masses.
        relative_difference: ``nonlinear / linear - 1`` per statistic (None where the
            linear one is 0 or either is not finite).
        linear_responses, nonlinear_responses: the per-mass values (the nonlinear ones with
            the linear model's static state).
    """

    linear: dict[str, float]
    nonlinear: dict[str, float]
    relative_difference: dict[str, float | None]
    linear_responses: Responses
    nonlinear_responses: Responses

    def to_dict(self) -> dict[str, Any]:
        return {"linear": dict(self.linear), "nonlinear": dict(self.nonlinear),
                "relative_difference": dict(self.relative_difference),
                "per_mass": {"wk_rms_linear_mps2": self.linear_responses.wk_rms_mps2.tolist(),
                             "wk_rms_nonlinear_mps2":
                                 self.nonlinear_responses.wk_rms_mps2.tolist()}}


@dataclass
class VerifyResult:
    """The nonlinear check of several designs on the same sampled masses and roads.

    ``success``, ``message`` and ``nfev`` (simulations run) as the other results.

    Attributes:
        designs: name -> :class:`DesignCheck`.
        masses_kg: the sampled masses, ``(n,)``.
        settings: ``n``, ``seed``, the road (``iso_class``, ``speed_mps``, ``band_hz``),
            ``window_s``, ``settle_s``.
    """

    designs: dict[str, DesignCheck]
    masses_kg: NDArray[np.float64]
    settings: dict[str, Any] = field(default_factory=dict)

    @property
    def nfev(self) -> int:
        """Nonlinear simulations run (one per design and mass)."""
        return len(self.designs) * int(self.masses_kg.size)

    @property
    def success(self) -> bool:
        """Every simulated statistic is finite."""
        return all(math.isfinite(v) for d in self.designs.values()
                   for v in d.nonlinear.values())

    @property
    def message(self) -> str:
        """The largest relative difference of the mean comfort, in words."""
        worst = max((abs(d.relative_difference["wk_rms_mean_mps2"] or 0.0), name)
                    for name, d in self.designs.items())
        return (f"{self.nfev} nonlinear simulations; the mean W_k RMS differs from the "
                f"linear model's by at most {worst[0]:.2%} ({worst[1]})")

    def to_dict(self) -> dict[str, Any]:
        """The ``verify`` object of ``busuq design run --verify N --json``."""
        out: dict[str, Any] = {name: d.to_dict() for name, d in self.designs.items()}
        out["masses_kg"] = self.masses_kg.tolist()
        out["settings"] = {**self.settings, "band_hz": list(self.settings["band_hz"])}
        return out


def verify(problem: Problem, designs: Mapping[str, BusParams], n: int, *, seed: int = 0,
           iso_class: str | None = None, window_s: float = 100.0, settle_s: float = 5.0,
           batch: int = 8, workers: int | None = None, scheduler: str | None = None,
           progress: Callable[[int, int], None] | None = None) -> VerifyResult:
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
        :class:`VerifyResult` (its ``to_dict()``: ``{name: {"linear": stats, "nonlinear":
        stats, "relative_difference": {...}, "per_mass": {...}}, "masses_kg": [...],
        "settings": {...}}``).
    """
    n = check_count("n", n, 1, 10_000)
    batch = check_count("batch", batch, 1, 10_000)
    f1, f2 = problem.road.band_hz
    check_number("settle_s", settle_s, "s", 0.0, 600.0)
    check_number("window_s", window_s, "s", 10.0 / f1, 3600.0)
    check_dask(workers, scheduler)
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
        with dask_client(workers, scheduler) as client:
            futs = {(name, a): client.submit(simulate_rms, designs[name], masses[a:b],
                                             seeds[a:b], nthread=1, pure=False, **spec)
                    for name, a, b in tasks}
            for j, (key, fut) in enumerate(futs.items()):
                results[key] = fut.result()
                if progress:
                    progress(j + 1, len(tasks))
    checks: dict[str, DesignCheck] = {}
    for name, params in designs.items():
        parts = [results[(name, a)] for _, a, _ in [t for t in tasks if t[0] == name]]
        nl = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
        lin = responses(params, masses, lin_road)
        nonlin = Responses(mass_kg=masses, wk_rms_mps2=nl["wk_rms_mps2"],
                           accel_rms_mps2=nl["accel_rms_mps2"],
                           deflection_rms_m=nl["deflection_rms_m"],
                           wheel_load_rms_n=nl["wheel_load_rms_n"],
                           static_wheel_load_n=lin.static_wheel_load_n,
                           static_height_m=lin.static_height_m,
                           gauge_pressure_pa=lin.gauge_pressure_pa)
        s_lin = sampled_statistics(problem, lin)
        s_nl = sampled_statistics(problem, nonlin)
        rel = {k: (s_nl[k] / s_lin[k] - 1.0 if s_lin[k] != 0 and math.isfinite(s_lin[k])
                   and math.isfinite(s_nl[k]) else None) for k in s_lin}
        checks[name] = DesignCheck(linear=s_lin, nonlinear=s_nl, relative_difference=rel,
                                   linear_responses=lin, nonlinear_responses=nonlin)
    return VerifyResult(designs=checks, masses_kg=masses,
                        settings={"n": n, "seed": seed, **spec})
