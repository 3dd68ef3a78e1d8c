"""Uncertainty propagation of the sprung mass through the bus model (paper section 4).

Composes :mod:`busuq.uq` (distributions, sampling, MC/QMC/PCE, statistics) with
:mod:`busuq.envs` (the MuJoCo model, roads, the linear FRF). The model evaluated for the UQ is
:class:`BusResponseModel`: masses ``(n, 1)`` -> responses ``(n, T+1, 3)`` on the physics time
grid, the three responses being the CG vertical acceleration and the front-left deflection and
dynamic wheel load (the paper's Figures 12-14, Table 4), simulated in batches.

Masses outside the model's valid range (:data:`~busuq.envs.params.MASS_RANGE_KG`) have no
physical meaning; an input distribution whose support extends beyond it (a normal) is
truncated to it, and the truncated probability is reported (``truncated_probability``, computed
by :func:`physical_mass_distribution`; for ``ass2`` it is Phi((5,000 - 15,100) / 3,020), the
probability below 5,000 kg, see the example). The PCE then uses a standard normal germ mapped
by the truncated distribution's inverse CDF, so every Gauss node is a valid mass.

Like the paper, the study propagates a distribution as given otherwise; ``mass_range_kg``
truncates it to a range (e.g. the bus's physical one, empty to fully laden,
:func:`mass_input`), and every summary reports the probability the distribution puts
outside that physical range (``real`` 3.6 %, ``ass2`` 22 %).

Example:
    >>> from busuq import uq
    >>> _, cut = physical_mass_distribution(uq.load_distribution("ass2"))
    >>> f"{cut:.2e}"
    '4.12e-04'
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from busuq import uq
from busuq.envs.params import MASS_RANGE_KG, BusParams, with_overrides
from busuq.utils.validation import check_choice, check_count

#: Responses of the study: name -> (simulator channel, corner index or None).
RESPONSES: dict[str, tuple[str, int | None]] = {
    "cg_accel_mps2": ("cg_accel_mps2", None),
    "deflection_m": ("deflection_m", 0),
    "wheel_load_n": ("wheel_load_n", 0),
}
RESPONSE_UNITS = {"cg_accel_mps2": "m/s^2", "deflection_m": "m", "wheel_load_n": "N"}
RESPONSE_LABELS = {"cg_accel_mps2": "CG vertical acceleration (m/s²)",
                   "deflection_m": "FL suspension deflection (m)",
                   "wheel_load_n": "FL dynamic wheel load (N)"}
#: Uncertain parameters besides the mass: name -> dotted parameter paths set to its value
#: (front and rear together).
EXTRA_INPUTS: dict[str, tuple[str, ...]] = {
    "damping_n_s_per_m": ("front.damper.damping_n_s_per_m", "rear.damper.damping_n_s_per_m"),
    "tyre_stiffness_n_per_m": ("front.tyre.stiffness_n_per_m", "rear.tyre.stiffness_n_per_m"),
    "free_pressure_pa": ("front.air_spring.free_pressure_pa",
                         "rear.air_spring.free_pressure_pa"),
}
#: Paper's Figure 13 instants, s.
PAPER_INSTANTS_S = (1.4, 2.8, 4.1)


def physical_mass_distribution(dist: uq.Distribution) -> tuple[uq.Distribution, float]:
    """``dist`` truncated to the model's mass range if its support exceeds it.

    Returns:
        (distribution, probability outside the range that was cut off).
    """
    lo, hi = MASS_RANGE_KG
    s_lo, s_hi = dist.support
    if s_lo >= lo and s_hi <= hi:
        return dist, 0.0
    cut = uq.outside_probability(dist, lo, hi)
    if cut > 0.01:
        raise ValueError(
            f"distribution {dist.name or dist!r} puts {cut:.2%} of its mass outside the model's "
            f"range [{lo:g}, {hi:g}] kg (allowed: at most 1%)"
        )
    return uq.restrict(dist, lo, hi, f"distribution {dist.name or dist!r}")


def mass_input(dist_name: str, params: BusParams | None = None,
               mass_range_kg: Sequence[float] | None = None
               ) -> tuple[uq.Distribution, float, dict[str, Any]]:
    """The mass distribution a study propagates, and what it puts outside the bus's range.

    ``mass_range_kg`` None: the distribution as given (as the paper did), only cut to the
    model's valid range (:func:`physical_mass_distribution`); a pair ``(lo, hi)`` in kg:
    truncated to it (inside the model's range; an error if it holds no probability).

    Returns:
        ``(distribution, cut probability, info)``; ``info`` has ``physical_range_kg`` (the
        bus's empty to fully laden mass), ``outside_physical_range_probability`` (of the
        distribution as given) and ``mass_range_kg`` (the truncation asked for, or None).
    """
    from busuq.envs.mass_range import physical_mass_range

    params = params or BusParams()
    raw = uq.load_distribution(dist_name)
    phys = params.mass_range_kg
    info: dict[str, Any] = {"physical_range_kg": [float(phys[0]), float(phys[1])],
                            "outside_physical_range_probability":
                                uq.outside_probability(raw, *phys),
                            "mass_range_kg": None}
    if mass_range_kg is None:
        dist, cut = physical_mass_distribution(raw)
    else:
        rng_kg = physical_mass_range(mass_range_kg, params)
        dist, cut = uq.restrict(raw, *rng_kg, f"distribution {dist_name!r}")
        info["mass_range_kg"] = [rng_kg[0], rng_kg[1]]
    return dist, cut, info


@dataclass
class BusResponseModel:
    """The UQ model: inputs ``(n, d)`` -> responses ``(n, T+1, 3)``.

    Column 0 is the sprung mass (kg); further columns, named by ``extra_inputs``, are
    parameters of :data:`EXTRA_INPUTS` (each sample becomes its own parameter set in the
    batch, :func:`busuq.envs.simulate.simulate` ``per_sim_params``).

    Args:
        road: the road (shared by every sample).
        duration_s: simulated time, s.
        params: bus parameters (the mass among them is ignored).
        extra_inputs: names of the inputs after the mass (keys of :data:`EXTRA_INPUTS`).
        chunk: samples per native batch call (bounds memory).
        nthread: simulation threads (default: all cores; results do not depend on it).
        progress: show a progress bar over chunks.
    """

    road: Any
    duration_s: float
    params: BusParams = field(default_factory=BusParams)
    extra_inputs: tuple[str, ...] = ()
    chunk: int = 500
    nthread: int | None = None
    progress: bool = False
    n_calls: int = 0

    def __post_init__(self) -> None:
        from busuq.envs.model import BusModel

        self._bus = BusModel(self.params)
        dt = self._bus.timestep_s
        self.time_s = np.arange(int(round(self.duration_s / dt)) + 1) * dt

    def __call__(self, inputs: NDArray) -> NDArray[np.float64]:
        from tqdm.auto import tqdm

        from busuq.envs.simulate import simulate

        x = np.asarray(inputs, float)
        x = x[:, None] if x.ndim == 1 else x
        if x.shape[1] != 1 + len(self.extra_inputs):
            raise ValueError(f"inputs have {x.shape[1]} columns; expected mass plus "
                             f"{list(self.extra_inputs)}")
        masses = x[:, 0]
        per_sim = None
        if self.extra_inputs:
            per_sim = [with_overrides(self.params, {path: row[j + 1]
                                                    for j, name in enumerate(self.extra_inputs)
                                                    for path in EXTRA_INPUTS[name]})
                       for row in x]
        out = np.empty((masses.size, self.time_s.size, len(RESPONSES)))
        starts = range(0, masses.size, self.chunk)
        bar = tqdm(starts, desc="simulating", unit="chunk", disable=not self.progress,
                   leave=False)
        for s in bar:
            sl = slice(s, min(masses.size, s + self.chunk))
            res = simulate(masses[sl], self.road, self.duration_s, bus=self._bus,
                           channels=sorted({c for c, _ in RESPONSES.values()}),
                           per_sim_params=None if per_sim is None else per_sim[sl],
                           nthread=self.nthread)
            for j, (channel, corner) in enumerate(RESPONSES.values()):
                arr = res[channel]
                out[sl, :, j] = arr if corner is None else arr[..., corner]
        self.n_calls += int(masses.size)
        return out


def response_summary(time_s: NDArray, mean: NDArray, variance: NDArray) -> dict[str, Any]:
    """Per response: MVR (max over time of |mean|), MMR (max over time of the variance)."""
    out: dict[str, Any] = {}
    for j, name in enumerate(RESPONSES):
        m, v = mean[:, j], variance[:, j]
        i_m, i_v = int(np.argmax(np.abs(m))), int(np.argmax(v))
        out[name] = {"max_abs_mean": float(abs(m[i_m])), "t_max_abs_mean_s": float(time_s[i_m]),
                     "max_var": float(v[i_v]), "t_max_var_s": float(time_s[i_v]),
                     "unit": RESPONSE_UNITS[name]}
    return out


@dataclass
class UQRun:
    """The outcome of :func:`run_uq`."""

    summary: dict[str, Any]
    time_s: NDArray[np.float64]
    masses_kg: NDArray[np.float64]
    outputs: NDArray[np.float64] | None
    """``(n, T+1, 3)`` sampled responses (MC/QMC), None for PCE."""
    mean: NDArray[np.float64]
    variance: NDArray[np.float64]
    result: Any = None


def run_uq(dist_name: str, method: str, samples: int, *, seed: int, road: Any,
           duration_s: float, params: BusParams | None = None, degree: int | None = None,
           sampler: str = "inverse", fit: str = "quadrature", nthread: int | None = None,
           progress: bool = False, n_validation: int | None = None,
           mass_range_kg: Sequence[float] | None = None) -> UQRun:
    """Propagate a mass distribution through the bus model.

    Args:
        dist_name: ``"real"``, ``"ass1"``, ``"ass2"`` or a distribution JSON file.
        method: ``"mc"``, ``"qmc"`` (Sobol) or ``"pce"``.
        samples: MC/QMC sample count, or the PCE's number of model evaluations.
        seed: seed of every random draw (SPEC 7).
        road, duration_s, params: the simulation.
        degree: PCE total degree (default: from ``samples``).
        sampler: MC masses by ``"inverse"`` CDF or ``"rejection"`` sampling (the paper's).
        fit: PCE ``"quadrature"`` (Gauss-Hermite) or ``"regression"`` (Sobol points).
        n_validation: PCE: independent evaluations behind the reported validation error
            (default: :func:`busuq.uq.pce`'s, 20 for quadrature, the corrected
            leave-one-out error for regression); they count in ``n_evaluations``.
        mass_range_kg: truncate the distribution to ``(lo, hi)`` kg (default: as given; see
            :func:`mass_input`; the summary reports the probability outside the bus's
            physical range either way).

    Raises:
        ValueError: unknown distribution/method/sampler, a bad count, a PCE degree too high.
    """
    check_choice("method", method, ("mc", "qmc", "pce"))
    check_choice("sampler", sampler, ("inverse", "rejection"))
    samples = check_count("samples", samples, lo=1)
    if method in ("mc", "qmc") and samples < 2:
        raise ValueError(f"samples={samples} must be >= 2 for {method} (a variance needs 2)")
    params = params or BusParams()
    dist, cut, range_info = mass_input(dist_name, params, mass_range_kg)
    model = BusResponseModel(road, duration_s, params, nthread=nthread, progress=progress)
    rng = np.random.default_rng(seed)
    info: dict[str, Any] = {}
    if method == "mc" and sampler == "rejection":
        rej = uq.rejection_sample(dist, samples, rng)
        masses = rej.samples
        info = {"acceptance_rate": float(rej.acceptance_rate), "envelope_M": float(rej.M)}
        y = model(masses[:, None])
        mean, var = y.mean(axis=0), y.var(axis=0, ddof=1)
        result = None
    elif method in ("mc", "qmc"):
        result = uq.propagate(model, dist, method=method, n=samples, rng=rng)
        masses, y = result.inputs[:, 0], result.outputs
        mean, var = result.mean, result.variance
    else:
        cont, w_cont = dist.continuous_part()
        atoms = dist.atoms
        if cont is None:
            raise ValueError(f"distribution {dist_name!r} is all point masses "
                             f"{[v for v, _ in atoms]} kg: use --method mc (a polynomial "
                             "chaos needs a continuous part)")
        result = uq.pce(model, cont, n=samples, degree=degree, fit=fit, rng=rng,
                        n_validation=n_validation, degree_criterion=worst_response_error)
        masses, y = result.inputs[:, 0], None
        mean, var = result.mean, result.variance
        info = {"degree": int(result.degree), "fit": fit, "germ": result.germ,
                "n_fit_evaluations": result.n_evaluations, **pce_errors(result)}
        if atoms:
            # the expansion covers the continuous part; every atom is one exact evaluation
            m_at = np.array([v for v, _ in atoms], float)
            p_at = np.array([pr for _, pr in atoms], float)
            y_at = model(m_at[:, None])
            mean, var = uq.mixture_moments(w_cont, result.mean, result.variance, p_at, y_at)
            masses = np.concatenate([masses, m_at])
            info["atoms"] = [{"mass_kg": float(v), "probability": float(pr)}
                             for v, pr in atoms]
            info["continuous_probability"] = float(w_cont)
            info["validation_error_of"] = "the continuous part's expansion"
    summary = {
        "dist": dist_name, "method": method, "samples": int(samples),
        "n_evaluations": int(model.n_calls), "seed": int(seed),
        "sampler": sampler if method == "mc" else None,
        "mass_kg": {"mean": float(dist.mean()), "std": float(dist.std()),
                    "truncated_probability": cut, **range_info,
                    "sample_mean": float(np.mean(masses)), "sample_min": float(np.min(masses)),
                    "sample_max": float(np.max(masses))},
        "road": road.describe() if hasattr(road, "describe") else {},
        "duration_s": float(model.time_s[-1]), "timestep_s": float(model.time_s[1]),
        "corner": "fl",
        "responses": response_summary(model.time_s, mean, var),
        **({method: info} if info else {}),
    }
    return UQRun(summary=summary, time_s=model.time_s, masses_kg=np.asarray(masses),
                 outputs=y, mean=mean, variance=var, result=result)


def run_campaign_study(dist_name: str, method: str, samples: int, *, seed: int, road: Any,
                       duration_s: float, params: BusParams, campaign_dir: Any,
                       chunk_size: int, workers: int | None = None,
                       scheduler: str | None = None, resume: bool = False,
                       record_every: int = 10, road_per_sample: bool = False,
                       mass_range_kg: Sequence[float] | None = None,
                       progress: bool = True) -> dict[str, Any]:
    """MC/QMC over a chunked, resumable campaign (serial, local Dask or a scheduler): the
    ``busuq uq run --campaign-dir`` study, returning its summary (the run's keys plus
    ``campaign``).

    The masses (:func:`busuq.uq.campaign_inputs`) and every simulated response are the same
    bits as in the run without a campaign (the simulation does not depend on the chunking or
    the thread count). What a campaign stores may differ: by default the responses every
    ``record_every`` = 10 physics steps in float32, so 10^5-10^6 samples fit on disk; the
    MVR / MMR of the summary are then maxima over that 10 ms grid of statistics of float32
    values, which misses a peak between stored instants (a relative 5e-5 on the CG
    acceleration's MVR for the 1 Hz sine) and rounds each value to 6e-8. With
    ``--record-every 1`` the series are stored at every step in float64 and the summary's
    statistics equal the run's bit for bit (tested). Per-sample peaks (``mean_of_max_abs``)
    and W_k RMS are computed at the full rate in float64 either way.

    Raises:
        ValueError: unknown distribution or method, bad counts, or a campaign folder that
            holds a different or unfinished campaign without ``resume``.
    """
    import json

    from busuq.envs import roads
    from busuq.envs.simulate import simulate

    check_choice("method", method, ("mc", "qmc"))
    samples = check_count("samples", samples, lo=2)
    every = check_count("record_every", record_every, lo=1)
    dist, cut, range_info = mass_input(dist_name, params, mass_range_kg)
    x = uq.campaign_inputs([dist], samples, seed=seed,
                           method="random" if method == "mc" else "sobol")
    road_seeds = uq.sample_seeds(seed, samples) if road_per_sample else None
    series_dtype = np.float64 if every == 1 else np.float32
    duration = duration_s
    road_desc = road.describe()

    def fn(chunk: np.ndarray) -> dict:
        masses = chunk[:, 0]
        if road_seeds is not None:
            # seeds are a pure function of the sample index (the chunk carries it)
            idx = chunk[:, 1].astype(int)
            spec = {k: v for k, v in road_desc.items() if k not in ("kind", "seed")}
            rr = [roads.make_road(road_desc["kind"], **spec, seed=int(road_seeds[i]))
                  for i in idx]
        else:
            rr = road
        res = simulate(masses, rr, duration, params=params,
                       channels=sorted({c for c, _ in RESPONSES.values()}), nthread=1)
        full = np.stack([res[channel] if corner is None else res[channel][..., corner]
                         for channel, corner in RESPONSES.values()], axis=-1)
        return {"series": full[:, ::every].astype(series_dtype),  # every `every` steps
                "max_abs": np.max(np.abs(full), axis=1),  # peaks at the full 1 ms rate
                "wk_rms_mps2": res.wk_rms()}

    inputs = np.column_stack([x, np.arange(samples, dtype=float)])
    settings = {"dist": dist_name, "method": method, "duration_s": duration,
                "record_every": every, "series_dtype": np.dtype(series_dtype).name,
                "road": road_desc, "road_per_sample": bool(road_seeds is not None),
                "params": params.to_dict()}
    camp = uq.run_campaign(fn, inputs, campaign_dir, chunk_size=chunk_size,
                           seed=seed, settings=json.loads(json.dumps(settings)),
                           workers=workers, scheduler=scheduler, resume=resume,
                           progress=progress)
    series = camp.outputs["series"].astype(float)
    dt = params.sim.timestep_s
    t = np.arange(series.shape[1]) * dt * every
    mean, var = series.mean(axis=0), series.var(axis=0, ddof=1)
    summary = {
        "dist": dist_name, "method": method, "samples": samples,
        "n_evaluations": samples, "seed": seed,
        "mass_kg": {"mean": float(dist.mean()), "std": float(dist.std()),
                    "truncated_probability": cut, **range_info,
                    "sample_mean": float(np.mean(x[:, 0])),
                    "sample_min": float(np.min(x[:, 0])),
                    "sample_max": float(np.max(x[:, 0]))},
        "road": road_desc, "road_per_sample": road_seeds is not None,
        "duration_s": duration, "corner": "fl",
        "responses": response_summary(t, mean, var),
        "campaign": {"dir": str(camp.out_dir), "chunks": camp.n_chunks,
                     "computed": len(camp.computed), "skipped": len(camp.skipped),
                     "record_every_steps": every,
                     "record_dt_s": dt * every, "series_dtype": np.dtype(series_dtype).name},
        "mean_of_max_abs": {name: float(np.mean(camp.outputs["max_abs"][:, j]))
                            for j, name in enumerate(RESPONSES)},
        "wk_rms_mean_mps2": float(np.mean(camp.outputs["wk_rms_mps2"])),
    }
    return summary


def run_sobol(dist_name: str, samples: int, *, seed: int, road: Any, duration_s: float,
              params: BusParams | None = None, cv: dict[str, float] | None = None,
              degree: int | None = None, nthread: int | None = None,
              progress: bool = False,
              mass_range_kg: Sequence[float] | None = None) -> dict[str, Any]:
    """Sobol indices of the responses to the mass and three suspension parameters.

    ``mass_range_kg`` truncates the mass distribution as in :func:`run_uq`.

    Inputs (independent): the sprung mass from ``dist_name`` and normal variations of the
    damper coefficient, the tyre stiffness and the air springs' free pressure about their
    values in ``params`` with coefficients of variation ``cv`` (default 10 %, 5 %, 5 %).
    A regression PCE (scrambled Sobol points, least squares, degree from ``samples``) gives
    first-order and total indices per instant; they are reported at the instant of the
    largest variance and aggregated over time (``sum_t S_i(t) V(t) / sum_t V(t)``).

    Raises:
        ValueError: a bad count/CV, or too few samples for the degree.
    """
    params = params or BusParams()
    cv = {"damping_n_s_per_m": 0.10, "tyre_stiffness_n_per_m": 0.05,
          "free_pressure_pa": 0.05, **(cv or {})}
    nominal = {"damping_n_s_per_m": params.front.damper.damping_n_s_per_m,
               "tyre_stiffness_n_per_m": params.front.tyre.stiffness_n_per_m,
               "free_pressure_pa": params.front.air_spring.free_pressure_pa}
    names = tuple(EXTRA_INPUTS)
    if unknown := set(cv) - set(names):
        raise ValueError(f"cv: unknown inputs {sorted(unknown)}; known: {list(names)}")
    for name in names:
        if not (0 < cv[name] <= 0.3):
            raise ValueError(f"cv[{name!r}]={cv[name]!r} must be in (0, 0.3]")
    samples = check_count("samples", samples, lo=10)
    mass, cut, range_info = mass_input(dist_name, params, mass_range_kg)
    marginals = [mass] + [uq.Truncated(uq.Normal(nominal[n], cv[n] * nominal[n]),
                                       0.5 * nominal[n], 1.5 * nominal[n], name=n, unit="")
                          for n in names]
    joint = uq.Joint(marginals, names=("mass_kg", *names))
    model = BusResponseModel(road, duration_s, params, extra_inputs=names, nthread=nthread,
                             progress=progress)
    res = uq.pce(model, joint, n=samples, degree=degree, fit="regression",
                 rng=np.random.default_rng(seed), degree_criterion=worst_response_error)
    var = np.maximum(np.asarray(res.variance, float), 0.0)  # (T+1, 3)
    s1, st = np.asarray(res.sobol_first), np.asarray(res.sobol_total)  # (d, T+1, 3)
    out: dict[str, Any] = {}
    for j, resp in enumerate(RESPONSES):
        k = int(np.argmax(var[:, j]))
        w = var[:, j] / var[:, j].sum()
        out[resp] = {
            "t_max_var_s": float(model.time_s[k]),
            "first_order_at_max_var": dict(zip(joint.names, map(float, s1[:, k, j]),
                                               strict=True)),
            "total_at_max_var": dict(zip(joint.names, map(float, st[:, k, j]), strict=True)),
            "first_order_aggregated": dict(zip(joint.names, map(float, s1[:, :, j] @ w),
                                               strict=True)),
            "total_aggregated": dict(zip(joint.names, map(float, st[:, :, j] @ w),
                                         strict=True)),
        }
    return {"dist": dist_name, "samples": samples, "seed": seed, "degree": int(res.degree),
            "n_evaluations": int(model.n_calls), **pce_errors(res),
            "inputs": {"mass_kg": {"dist": dist_name, "mean": mass.mean(), "std": mass.std(),
                                   "truncated_probability": cut, **range_info},
                       **{n: {"mean": nominal[n], "cv": cv[n], "truncated_to": [0.5, 1.5]}
                          for n in names}},
            "road": road.describe() if hasattr(road, "describe") else {},
            "duration_s": float(model.time_s[-1]), "corner": "fl", "responses": out}


def pooled_over_time(result: Any, per_output: Any) -> list[float]:
    """A PCE's relative error per response, pooled over time, from its per-instant values.

    :func:`pooled_with_variance` with the expansion's variance
    (:attr:`busuq.uq.PCEResult.variance`) as the weights.

    Args:
        result: a :class:`busuq.uq.PCEResult` with outputs ``(n, T, responses)``.
        per_output: relative errors per instant and response, shape ``(T, responses)``.
    """
    return pooled_with_variance(result.variance, per_output)


def pooled_with_variance(variance: Any, per_output: Any) -> list[float]:
    """Relative errors per response pooled over time: ``sum_t e_t var_t / sum_t var_t``.

    Only the instants whose variance exceeds 1e-12 of the response's peak variance count:
    instants with (numerically) zero variance, such as the rest start, carry no weight
    instead of an undefined ratio. A non-finite error at an instant that does carry weight
    is reported as infinite.

    Args:
        variance: the responses' variance per instant, shape ``(T, responses)``.
        per_output: relative errors per instant and response, shape ``(T, responses)``.
    """
    var = np.maximum(np.asarray(variance, float), 0.0)
    err = np.asarray(per_output, float)
    weight = np.where(var > 1e-12 * var.max(axis=0, keepdims=True), var, 0.0)
    bad = (weight > 0) & ~np.isfinite(err)
    num = np.where(weight > 0, np.where(np.isfinite(err), err, 0.0) * weight, 0.0).sum(axis=0)
    den = weight.sum(axis=0)
    return [math.inf if b.any() else (float(a / d) if d > 0 else 0.0)
            for a, d, b in zip(num, den, bad.T, strict=True)]


def worst_response_error(per_output: Any, variance: Any) -> float:
    """The degree criterion of the bus-response PCEs: each response's relative error
    pooled over time (:func:`pooled_with_variance`), the worst response's (the responses
    have different units, so no response outweighs another by its unit)."""
    return max(pooled_with_variance(variance, per_output))


def pce_errors(result: Any) -> dict[str, Any]:
    """The error figures of a bus-response PCE, per response pooled over time.

    ``validation_error`` (the relative generalisation error estimate,
    :attr:`busuq.uq.PCEResult.validation_error`), how it was estimated
    (``validation_method``, ``n_validation``), for a regression fit the standard and the
    corrected leave-one-out errors (``loo_error``, ``corrected_loo_error``), and how the
    degree was chosen (``degree_selection``: ``given``, ``budget`` or ``corrected_loo``;
    for the last, ``degree_errors``: each candidate degree's corrected LOO error, the worst
    response's pooled over time, :func:`worst_response_error`, the criterion of the
    choice).
    """
    out: dict[str, Any] = {
        "validation_error": dict(zip(RESPONSES, pooled_over_time(
            result, result.validation_error_output), strict=True)),
        "validation_method": result.validation_method,
        "n_validation": result.n_validation,
    }
    if result.loo_error_output is not None:
        for key in ("loo_error", "corrected_loo_error"):
            out[key] = dict(zip(RESPONSES, pooled_over_time(result, getattr(
                result, f"{key}_output")), strict=True))
    out["degree_selection"] = result.degree_selection
    if result.degree_errors is not None:
        out["degree_errors"] = {str(k): v for k, v in result.degree_errors.items()}
    return out


def frf_bundle(params: BusParams, masses_kg: NDArray, freqs_hz: NDArray, *,
               rear_delay_s: float | None = None) -> dict[str, NDArray[np.float64]]:
    """|FRF| per sampled mass, ``(n, nf)`` each: CG accel, FL deflection, FL wheel load."""
    from busuq.envs.linear import frf

    out: dict[str, list] = {name: [] for name in RESPONSES}
    for s in range(0, len(masses_kg), 500):
        h = frf(params, masses_kg[s:s + 500], freqs_hz, rear_delay_s=rear_delay_s)
        for name, (channel, corner) in RESPONSES.items():
            a = h[channel]
            out[name].append(np.abs(a if corner is None else a[..., corner]))
    return {k: np.concatenate(v) for k, v in out.items()}


def relative_error(assumed: float, real: float) -> float:
    """(assumed - real) / |real|."""
    return (assumed - real) / abs(real) if real else math.nan


def table4(runs: dict[str, UQRun], reference: str = "real") -> dict[str, Any]:
    """The Table 4 analogue: MVR and MMR per response and distribution, with relative errors."""
    ref = runs[reference].summary["responses"]
    table: dict[str, Any] = {}
    for name in RESPONSES:
        row: dict[str, Any] = {}
        for label, run in runs.items():
            r = run.summary["responses"][name]
            row[label] = {"mvr": r["max_abs_mean"], "mmr": r["max_var"]}
            if label != reference:
                row[label]["mvr_re"] = relative_error(r["max_abs_mean"], ref[name]["max_abs_mean"])
                row[label]["mmr_re"] = relative_error(r["max_var"], ref[name]["max_var"])
        table[name] = row
    return table

