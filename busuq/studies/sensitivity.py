"""Which imperfection of the bus as built costs a controller most: Sobol indices by PCE.

:func:`sensitivity_study` varies the realism parameters of the env (:mod:`busuq.envs.settings`)
in a band around the ``as_built`` profile, and the sprung mass over the real fleet, and
decomposes the variance of a controller's W_k change against passive (and of its
wheel-load change) into Sobol indices (first order and total) with busuq's polynomial
chaos (:func:`busuq.uq.pce`, least squares on a uniform germ, points drawn with the numpy
Generator and mapped by the germ's inverse CDF).

The inputs (:func:`sensitivity_parameters`, every range documented in docs/env.md,
"Sensitivity"):

- ``actuator_time_constant_s``: uniform on [0, 2 tau], tau the profile's lag of the
  controller's action mode (15 ms semi-active, 20 ms active);
- ``actuator_delay_steps``: the integer transport delay, uniform on {0, 1, 2} control
  periods (the profile has 0 semi-active and 1 active). It stays an integer input: one
  expansion of the continuous inputs per delay level, combined exactly
  (:func:`busuq.uq.stratified_sobol`), since a polynomial in a continuous stand-in would
  fit a step where one whole period of delay changes the response by tens of points;
- the sensor noise ``accel_noise_std_mps2``, ``wheel_accel_noise_std_mps2``,
  ``deflection_noise_std_m``: uniform on [0, 2x] the profile's value (left out for a
  controller that observes the full state, which reads no sensor);
- with the look-ahead preview, ``preview_noise_std_m`` and ``preview_latency_s`` on
  [0, 2x] the profile's, and the camera window's near end ``preview_range_near_m`` on
  [0, min(2 x 4.5 m, 0.75 far)] (the far end is the controller's own);
- ``mass_kg``: the real fleet distribution truncated to the bus's range (as the env draws).

The other realism arguments keep the ``as_built`` profile's values (the leaky velocity
integration, no biases, no force-rate limit). A model-based controller is designed for the
bus of each point (its default ``design_realism``; ``design_realism="ideal"``: the ideal
design on every point's bus); a learned policy ``NAME`` runs as the shipped
``NAME_as_built`` where there is one (else as ``NAME``), its first training run.

Each point of the expansion is ``episodes`` episodes of the controller on that bus at that
mass (the reset seeds ``eval_seeds(seed, episodes)``: the same roads, road classes, speeds
and noise sequences at every point, so the response is a smooth function of the inputs),
against the passive damper on the same episodes and mass. The error figure is the fit's
leave-one-out error (plain and small-sample corrected, per level, and pooled over the
levels relative to the total variance) and the error at ``checks`` fresh direct
evaluations per level that no fit has seen (listed, so it can be checked).

Points are evaluated as :func:`busuq.uq.run_campaign` chunks in ``out/points/``
(resumable, serially or on Dask: the same numbers bit for bit, every point on one BLAS
thread). Outputs: ``sensitivity.json``, ``sensitivity.md``, ``sensitivity.png`` (the
indices per controller), written together at the end.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from busuq.utils.atomic import atomic_path, nan_to_none
from busuq.utils.validation import check_count, check_number

__all__ = ["DEFAULT_BAND", "DEFAULT_CHECKS", "DEFAULT_EPISODES", "DEFAULT_SEED",
           "DELAY_LEVELS", "SENSITIVITY_FILES", "Parameter", "check_band", "check_policies",
           "evaluate_points", "plot_indices", "sensitivity_markdown", "sensitivity_parameters",
           "sensitivity_study", "sobol_by_delay"]

#: Episodes per point by default.
DEFAULT_EPISODES = 4
#: Evaluation seed index by default (reset seeds ``eval_seeds(2, episodes)``; the
#: benchmark uses index 1).
DEFAULT_SEED = 2
#: Fresh direct evaluations per delay level that check the expansion, by default.
DEFAULT_CHECKS = 4
#: The actuator delay's levels (control periods), equally likely.
DELAY_LEVELS = (0, 1, 2)
#: The realism parameters' band by default: [0.5, 2] x the as-built profile's value (at
#: much better sensors than the profile's the as-built LQG has no stable design: docs/env.md)
DEFAULT_BAND = (0.5, 2.0)
#: The largest near end of the camera window: 2 x the profile's 4.5 m, at most this
#: fraction of the far end.
NEAR_OF_FAR = 0.75
#: The files written together at the end.
SENSITIVITY_FILES = ("sensitivity.json", "sensitivity.md", "sensitivity.png")
#: Points per campaign chunk (one Dask task).
CHUNK_POINTS = 4
#: The outputs of a point: the W_k change and the wheel-load change against passive, in
#: points (100 x the relative change).
OUTPUTS = ("wk_change_vs_passive", "wheel_load_change_vs_passive")
_FORMAT = 1


@dataclass(frozen=True)
class Parameter:
    """One input of the study.

    Attributes:
        name: the env argument (``mass_kg``: the episode's sprung mass;
            ``preview_range_near_m``: the near end of ``preview_range_m``).
        unit: its unit.
        low, high: its range (uniform; the mass: the support of its distribution).
        profile: the ``as_built`` profile's value (the mass: the distribution's mean).
        distribution: how it is drawn, in words.
    """

    name: str
    unit: str
    low: float
    high: float
    profile: float
    distribution: str


def _settings(env_kwargs: dict[str, Any]) -> Any:
    from busuq.envs.settings import EnvSettings

    return EnvSettings.from_kwargs(**{**env_kwargs, "realism": "as_built"})


def check_band(band: Sequence[float]) -> tuple[float, float]:
    """``band``: ``(lo, hi)`` factors of the profile's values, 0 <= lo < hi <= 10."""
    from busuq.utils.validation import check_pair

    lo, hi = check_pair("band", tuple(band), "x the profile", 0.0, 10.0, strict=True)
    return float(lo), float(hi)


def sensitivity_parameters(env_kwargs: dict[str, Any] | None = None,
                           band: Sequence[float] = DEFAULT_BAND
                           ) -> tuple[list[Parameter], Parameter, dict[str, str]]:
    """The inputs for a controller that runs with ``env_kwargs`` (its env keywords), each
    realism parameter uniform on ``[band[0], band[1]]`` x the profile's value.

    Returns:
        ``(continuous, delay, left_out)``: the continuous inputs (the mass last), the
        delay (its levels :data:`DELAY_LEVELS`), and the realism parameters left out
        with the reason (``{name: why}``).
    """
    s = _settings(dict(env_kwargs or {}))
    f_lo, f_hi = check_band(band)
    out: list[Parameter] = []
    left: dict[str, str] = {}

    def within(name: str, unit: str, value: float) -> None:
        out.append(Parameter(name, unit, f_lo * float(value), f_hi * float(value),
                             float(value), f"uniform [{f_lo:g}, {f_hi:g}] x profile"))

    within("actuator_time_constant_s", "s", s.actuator_time_constant_s)
    sensors = (("accel_noise_std_mps2", "m/s^2"), ("wheel_accel_noise_std_mps2", "m/s^2"),
               ("deflection_noise_std_m", "m"))
    for name, unit in sensors:
        if s.observe_full_state:
            left[name] = "the controller observes the full state (no sensor)"
        else:
            within(name, unit, getattr(s, name))
    camera = ("preview_noise_std_m", "preview_latency_s", "preview_range_near_m")
    if s.preview == "lookahead":
        within("preview_noise_std_m", "m", s.preview_noise_std_m)
        within("preview_latency_s", "s", s.preview_latency_s)
        near, far = s.preview_range_m
        from busuq.envs.settings import REALISM_PROFILES

        profile_near = float(REALISM_PROFILES["as_built"]["preview_range_m"][0])
        hi = min(f_hi * profile_near, NEAR_OF_FAR * float(far))
        lo = min(f_lo * profile_near, 0.5 * hi)
        out.append(Parameter("preview_range_near_m", "m", lo, hi, float(near),
                             f"uniform [{lo:g}, min({f_hi:g} x {profile_near:g}, "
                             f"{NEAR_OF_FAR:g} x far {float(far):g})] m"))
    else:
        for name in camera:
            left[name] = f"no look-ahead camera (preview={s.preview!r})"
    mass = _mass_distribution(s)
    lo, hi = mass.support
    out.append(Parameter("mass_kg", "kg", float(max(lo, s.mass_range()[0])),
                         float(min(hi, s.mass_range()[1])), float(mass.mean()),
                         "the real fleet, truncated to the bus's range"))
    delay = Parameter("actuator_delay_steps", "control periods", float(DELAY_LEVELS[0]),
                      float(DELAY_LEVELS[-1]), float(s.actuator_delay_steps),
                      "discrete uniform {" + ", ".join(map(str, DELAY_LEVELS)) + "}")
    return out, delay, left


def _mass_distribution(settings: Any) -> Any:
    from busuq.envs.settings import MassSource

    return MassSource("real", settings.mass_range()).dist


def _joint(params: Sequence[Parameter], env_kwargs: dict[str, Any]) -> Any:
    from scipy import stats

    from busuq.uq import FromScipy, as_joint

    dists = [(_mass_distribution(_settings(env_kwargs)) if p.name == "mass_kg"
              else FromScipy(stats.uniform(p.low, p.high - p.low))) for p in params]
    return as_joint(dists)


# ----------------------------------------------------------------------------- points
def _point_env(names: Sequence[str], row: NDArray, delay: int, env_kwargs: dict[str, Any],
               far_m: float | None) -> dict[str, Any]:
    env = {**env_kwargs, "realism": "as_built", "actuator_delay_steps": int(delay)}
    for name, v in zip(names, row, strict=True):
        if name == "preview_range_near_m":
            env["preview_range_m"] = (float(v), float(far_m))
        elif name != "mass_kg":
            env[name] = float(v)
    return env


def evaluate_points(x: NDArray, *, policy: str, options: dict[str, Any],
                    names: tuple[str, ...], delay: int, seeds: tuple[int, ...],
                    overrides: dict[str, Any]) -> dict[str, NDArray]:
    """The outputs at points ``x`` ``(m, d)`` (columns ``names``) with ``delay``: a chunk
    of the campaign, on one BLAS thread.

    Every point runs the controller on its bus (``realism="as_built"`` with the point's
    values) and mass on the episodes ``seeds``; the passive damper runs the same episodes
    at every point's mass in one vector env (it has no actuator lag nor sensor to be
    affected by the point's values).

    Returns:
        ``{"wk_change_vs_passive", "wheel_load_change_vs_passive"}`` in points, and the
        means ``wk_rms``, ``passive_wk_rms``, ``wheel_load_rms``, ``passive_wheel_load_rms``
        (``(m,)`` each).
    """
    from busuq.evaluation import evaluate_policy, one_blas_thread, resolve_policy

    names = tuple(names)
    mcol = names.index("mass_kg")
    k = len(seeds)
    with one_blas_thread():
        pol, kw = resolve_policy(policy, **options)
        far = _settings(kw).preview_range_m[1] if "preview_range_near_m" in names else None
        wk, wl = np.zeros(len(x)), np.zeros(len(x))
        for i, row in enumerate(np.asarray(x, float)):
            env = {**_point_env(names, row, delay, kw, far), **overrides}
            try:
                r = evaluate_policy(pol, seeds=list(seeds), mass_kg=float(row[mcol]),
                                    env_kwargs=env, batch_size=k)
            except ValueError as exc:
                at = ", ".join(f"{n}={v:.4g}" for n, v in zip(names, row, strict=True))
                raise ValueError(
                    f"policy={policy!r} cannot run on the bus at the point {at}, "
                    f"actuator_delay_steps={delay}: {exc} (a narrower band, --band LO:HI, "
                    "leaves such buses out)") from None
            wk[i] = r["per_episode"]["wk_accel_rms_mps2"].mean()
            wl[i] = r["per_episode"]["wheel_load_rms_n"].mean()
        ref = evaluate_policy("passive", seeds=list(seeds) * len(x),
                              mass_kg=np.repeat(np.asarray(x, float)[:, mcol], k),
                              env_kwargs=dict(overrides), batch_size=k * len(x))
    pwk = ref["per_episode"]["wk_accel_rms_mps2"].reshape(len(x), k).mean(axis=1)
    pwl = ref["per_episode"]["wheel_load_rms_n"].reshape(len(x), k).mean(axis=1)
    return {"wk_change_vs_passive": 100.0 * (wk / pwk - 1.0),
            "wheel_load_change_vs_passive": 100.0 * (wl / pwl - 1.0),
            "wk_rms": wk, "passive_wk_rms": pwk, "wheel_load_rms": wl,
            "passive_wheel_load_rms": pwl}


class _CampaignModel:
    """The model of one delay level: ``(m, d) -> (m, len(OUTPUTS))``, the points of each
    new set of inputs a resumable campaign in ``folder`` (named by the inputs and the
    settings), a set met again (the fit of the next output) taken from memory."""

    def __init__(self, fn: Callable[[NDArray], dict[str, NDArray]], folder: Path,
                 settings: dict[str, Any], resume: bool, client: Any, progress: bool) -> None:
        self.fn, self.folder, self.settings = fn, folder, settings
        self.resume, self.client, self.progress = resume, client, progress
        self.raw: dict[str, dict[str, NDArray]] = {}
        self.computed = 0
        self.reused = 0

    def __call__(self, x: NDArray) -> NDArray:
        from busuq.uq import run_campaign

        h = hashlib.sha256(np.ascontiguousarray(x).tobytes())
        h.update(json.dumps(self.settings, sort_keys=True).encode())
        tag = h.hexdigest()[:16]
        if tag not in self.raw:
            where = self.folder / tag
            if not self.resume:
                _clear_campaign(where)
            res = run_campaign(self.fn, x, where, chunk_size=CHUNK_POINTS,
                               settings=self.settings, client=self.client, resume=True,
                               progress=self.progress)
            size = [min(CHUNK_POINTS, len(x) - i * CHUNK_POINTS) for i in range(res.n_chunks)]
            self.computed += sum(size[i] for i in res.computed)
            self.reused += sum(size[i] for i in res.skipped)
            self.raw[tag] = res.outputs
        return np.column_stack([self.raw[tag][k] for k in OUTPUTS])

    def output(self, j: int) -> Callable[[NDArray], NDArray]:
        """The model of output ``j`` alone, ``(m, d) -> (m,)``."""
        return lambda x: self(x)[:, j]


def _clear_campaign(folder: Path) -> None:
    """Remove a campaign's own files (its manifest and chunks) from ``folder``."""
    if folder.is_dir():
        for p in folder.iterdir():
            if p.name == "manifest.json" or (p.name.startswith("chunk_")
                                             and p.suffix == ".npz"):
                p.unlink()


# ----------------------------------------------------------------------------- PCE
def sobol_by_delay(model: Callable[[int], Any], joint: Any, names: Sequence[str], *,
                   samples: int, checks: int, rng_seed: Sequence[int],
                   outputs: Sequence[str] = OUTPUTS) -> dict[str, Any]:
    """One regression PCE per delay level and output, and their exact combination.

    Args:
        model: ``delay -> m`` with ``m.output(j)`` the model ``(n, d) -> (n,)`` of output
            ``j`` at that delay (each output's fit draws the same points, so a model that
            remembers its evaluations pays for them once).
        joint: the continuous inputs' Joint (columns ``names``).
        names: the continuous inputs' names.
        samples: fit points per level (degree-adaptive by corrected leave-one-out, per
            output, up to the largest degree with twice as many points as terms).
        checks: fresh direct evaluations per level (>= 2).
        rng_seed: the seed of every level's generator: the same points (and fresh
            checks) at every delay level, so that the levels' fits differ only by what
            the delay changes (an output that does not depend on it gets exactly 0).
        outputs: the outputs' names.

    Returns:
        ``{output: {"indices": {"first_order", "total"}, "mean", "std", "mean_per_delay",
        "error", "levels"}}``; the indices name the continuous inputs and
        ``actuator_delay_steps``.
    """
    from busuq.uq import pce, stratified_sobol

    models = {d: model(d) for d in DELAY_LEVELS}
    w = np.full(len(DELAY_LEVELS), 1.0 / len(DELAY_LEVELS))
    all_names = [*names, "actuator_delay_steps"]
    out: dict[str, Any] = {}
    for j, name in enumerate(outputs):
        fits = [pce(models[d].output(j), joint, samples, fit="regression", germ="uniform",
                    rng=np.random.default_rng(list(rng_seed)), sampler="sobol",
                    n_validation=checks) for d in DELAY_LEVELS]
        st = stratified_sobol(fits, w)
        var = float(st.variance)
        out[name] = {
            "indices": {"first_order": {p: float(st.sobol_first[i])
                                        for i, p in enumerate(all_names)},
                        "total": {p: float(st.sobol_total[i])
                                  for i, p in enumerate(all_names)}},
            "mean": float(st.mean), "std": float(np.sqrt(max(var, 0.0))),
            "mean_per_delay": {str(d): float(st.level_means[i])
                               for i, d in enumerate(DELAY_LEVELS)},
            "error": _errors(fits, w, var, names),
            "levels": [{"actuator_delay_steps": d, "degree": f.degree, "terms": f.n_terms,
                        "fit_points": f.n_evaluations, "check_points": f.n_validation,
                        "degree_errors": {str(k): v for k, v in
                                          (f.degree_errors or {}).items()}}
                       for d, f in zip(DELAY_LEVELS, fits, strict=True)]}
    return out


def _errors(fits: list[Any], w: NDArray, var: float, names: Sequence[str]) -> dict[str, Any]:
    """An output's error figures: leave-one-out per level and pooled over the levels
    relative to the total variance, and the fresh direct evaluations."""
    per_level = []
    loo = cloo = 0.0
    checks = []
    for d, f, wk in zip(DELAY_LEVELS, fits, w, strict=True):
        v = float(np.var(f.outputs, ddof=1))
        loo += wk * float(f.loo_error) * v
        cloo += wk * float(f.corrected_loo_error) * v
        pred = f.predict(f.validation_inputs)
        for x, direct, p in zip(f.validation_inputs, f.validation_outputs, pred,
                                strict=True):
            checks.append({"actuator_delay_steps": d,
                           "inputs": {n: float(v) for n, v in zip(names, x, strict=True)},
                           "direct": float(direct), "pce": float(p),
                           "error": float(p - direct)})
        per_level.append({"actuator_delay_steps": d, "degree": f.degree,
                          "loo_error": float(f.loo_error),
                          "corrected_loo_error": float(f.corrected_loo_error),
                          "check_error": float(f.validation_error)})
    err = np.array([c["error"] for c in checks])
    direct = np.array([c["direct"] for c in checks])
    pooled = float(np.mean(err**2)) / var if var > 0 else (0.0 if not err.any() else np.inf)
    return {"loo_error": float(loo / var) if var > 0 else 0.0,
            "corrected_loo_error": float(cloo / var) if var > 0 else 0.0,
            "check_error": pooled,
            "check_rmse_points": float(np.sqrt(np.mean(err**2))),
            "check_max_abs_error_points": float(np.max(np.abs(err))),
            "check_std_points": float(np.std(direct, ddof=1)) if direct.size > 1 else 0.0,
            "definition": "mean squared error / total variance of the output over the "
                          "inputs (0: exact, 1: no better than the mean); leave-one-out: "
                          "the levels' LOO mean squared errors weighted by the levels' "
                          "probabilities; check: at the fresh points below",
            "per_level": per_level, "checks": checks}


# ----------------------------------------------------------------------------- study
def _resolve(policy: str, options: dict[str, Any]) -> tuple[str, dict[str, Any]]:
    """The policy run on the as-built bus and its env keywords (ValueError: a bad name)."""
    from busuq.evaluation import resolve_policy, shipped_policies
    from busuq.studies.benchmark import bus_policy

    run_as = bus_policy(policy, "as_built", shipped_policies())
    try:
        _, kw = resolve_policy(run_as, **options)
    except FileNotFoundError as exc:
        raise ValueError(str(exc)) from None
    return run_as, kw


def _policy_hash(name: str) -> str | None:
    from busuq.evaluation import policy_path, policy_runs
    from busuq.studies.benchmark import _files_hash

    path = policy_path(name)
    if path is None:
        return None
    return _files_hash([str(r) for r in policy_runs(path)][:1])


def _one_policy(policy: str, options: dict[str, Any], out: Path, *, episodes: int,
                seed: int, samples: int | None, checks: int, band: tuple[float, float],
                overrides: dict[str, Any], resume: bool, client: Any,
                progress: bool) -> dict[str, Any]:
    from busuq.evaluation import eval_seeds
    from busuq.studies.benchmark import _code_hash, _slug
    from busuq.uq import n_terms

    run_as, kw = _resolve(policy, options)
    cont, delay, left = sensitivity_parameters(kw, band)
    names = tuple(p.name for p in cont)
    n_fit = 2 * n_terms(2, len(names)) if samples is None else check_count(
        "samples", samples, n_terms(1, len(names)) + 1)
    seeds = tuple(eval_seeds(seed, episodes))
    settings = {"format": _FORMAT, "policy": run_as, "options": options, "names": names,
                "ranges": [[p.low, p.high] for p in cont], "seeds": list(seeds),
                "overrides": overrides, "code": _code_hash(), "files": _policy_hash(run_as)}
    t0 = time.perf_counter()
    models: dict[int, _CampaignModel] = {}

    def model(d: int) -> _CampaignModel:
        fn = functools.partial(evaluate_points, policy=run_as, options=options, names=names,
                               delay=d, seeds=seeds, overrides=overrides)
        models[d] = _CampaignModel(fn, out / "points" / _slug(policy) / f"delay_{d}",
                                   {**settings, "delay": d}, resume, client, progress)
        return models[d]

    res = sobol_by_delay(model, _joint(cont, kw), names, samples=n_fit, checks=checks,
                         rng_seed=[seed])
    points = sum(len(r["wk_rms"]) for m in models.values() for r in m.raw.values())
    return {
        "policy": policy, "policy_run": run_as, "options": options,
        "action_mode": _settings(kw).action_mode,
        "parameters": [{"name": p.name, "unit": p.unit, "low": p.low, "high": p.high,
                        "profile": p.profile, "distribution": p.distribution}
                       for p in [*cont, delay]],
        "left_out": left,
        "indices": res["wk_change_vs_passive"]["indices"],
        "error": res["wk_change_vs_passive"]["error"],
        "mean_points": res["wk_change_vs_passive"]["mean"],
        "std_points": res["wk_change_vs_passive"]["std"],
        "mean_points_per_delay": res["wk_change_vs_passive"]["mean_per_delay"],
        "wheel_load": {k: res["wheel_load_change_vs_passive"][k]
                       for k in ("indices", "error")} | {
            "mean_points": res["wheel_load_change_vs_passive"]["mean"],
            "std_points": res["wheel_load_change_vs_passive"]["std"],
            "mean_points_per_delay": res["wheel_load_change_vs_passive"]["mean_per_delay"]},
        "pce": {"fit": "regression", "germ": "uniform (Legendre)", "sampler": "sobol",
                "degree_selection": "corrected leave-one-out, per output and delay level",
                "levels": {k: res[k]["levels"] for k in OUTPUTS}},
        "evaluations": {"points": points,
                        "fit_points": n_fit * len(DELAY_LEVELS),
                        "check_points": checks * len(DELAY_LEVELS),
                        "episodes_per_point": episodes,
                        "controller_episodes": points * episodes,
                        "passive_episodes": points * episodes,
                        "computed_points": sum(m.computed for m in models.values()),
                        "reused_points": sum(m.reused for m in models.values())},
        "wall_s": time.perf_counter() - t0,
    }


def check_policies(policies: Sequence[str], options: dict[str, Any] | None = None,
                   band: Sequence[float] = DEFAULT_BAND) -> list[str]:
    """The policies of a study, each once, every name, option and the band valid (before
    any work; ValueError names the first bad one)."""
    pols = list(policies)
    if not pols:
        raise ValueError("policies=[] is empty; name at least one controller or policy")
    twice = sorted({p for p in pols if pols.count(p) > 1})
    if twice:
        raise ValueError(f"policies: {twice} named more than once")
    for p in pols:
        sensitivity_parameters(_resolve(p, dict(options or {}))[1], band)
    return pols


def sensitivity_study(out_dir: str | Path, policies: Sequence[str], *,
                      options: dict[str, Any] | None = None,
                      episodes: int = DEFAULT_EPISODES, seed: int = DEFAULT_SEED,
                      samples: int | None = None, checks: int = DEFAULT_CHECKS,
                      band: Sequence[float] = DEFAULT_BAND,
                      duration_s: float | None = None, resume: bool = True,
                      workers: int | None = None, scheduler: str | None = None,
                      client: Any = None, progress: bool = False,
                      command: str | None = None) -> dict[str, Any]:
    """Sobol indices of each controller's W_k and wheel-load change against passive over
    the realism parameters and the mass (see the module docstring).

    Args:
        out_dir: the output folder.
        policies: controller names, shipped policies or policy paths (one study each).
        options: controller options for every policy (``design_realism``, ``preview``, ...).
        episodes: episodes per point (>= 1).
        seed: evaluation seed index (reset seeds :func:`busuq.evaluation.eval_seeds`).
        samples: fit points per delay level (default: twice the terms of the degree-2
            expansion in the continuous inputs; at least the degree-1 terms + 1).
        checks: fresh direct evaluations per delay level (>= 2).
        band: ``(lo, hi)``: each realism parameter uniform on ``[lo, hi]`` x its
            ``as_built`` profile value (default ``(0, 2)``; the camera's near end on
            ``[lo x 4.5 m, min(hi x 4.5 m, 0.75 far)]``).
        duration_s: episode duration, s (default: the env's 10 s).
        resume: reuse the points of an earlier run in ``out_dir/points``.
        workers, scheduler, client: evaluate the points on Dask
            (:func:`busuq.uq.dask_client`); the same numbers as serially, bit for bit.
        progress: progress bars (stderr).
        command: the command line to print in the report.

    Returns:
        The contents of ``sensitivity.json``: for one policy its study (``indices`` with
        ``first_order`` and ``total`` per parameter, ``error``, ``wheel_load``, ...), for
        several ``{"policies": [...]}``.

    Raises:
        ValueError: a bad argument (named, with its allowed range).
    """
    from busuq.uq import check_dask, dask_client

    band = check_band(band)
    opts = dict(options or {})
    pols = check_policies(policies, opts, band)
    check_count("episodes", episodes, 1, 1000)
    check_count("seed", seed, 0)
    check_count("checks", checks, 2, 1000)
    check_dask(workers, scheduler)
    overrides: dict[str, Any] = {}
    if duration_s is not None:
        overrides["episode_duration_s"] = check_number("duration_s", duration_s, "s", 0.0,
                                                       600.0, lo_open=True)
    out = Path(out_dir)
    t0 = time.perf_counter()
    dask = workers is not None or scheduler is not None or client is not None
    with (dask_client(workers, scheduler, client) if dask
          else contextlib.nullcontext()) as c:
        studies = [_one_policy(p, opts, out, episodes=episodes, seed=seed, samples=samples,
                               checks=checks, band=band, overrides=overrides,
                               resume=resume, client=c, progress=progress) for p in pols]
    common = {"study": "sensitivity",
              "settings": {"episodes_per_point": episodes, "seed": seed, "checks": checks,
                           "samples": samples, "duration_s": duration_s,
                           "band": list(band),
                           "delay_levels": list(DELAY_LEVELS)},
              "executor": "serial" if not dask else "dask",
              "wall_s": time.perf_counter() - t0, "command": command}
    result = ({**common, **studies[0]} if len(studies) == 1
              else {**common, "policies": studies})
    _write_outputs(out, result, studies)
    return result


# ----------------------------------------------------------------------------- outputs
def _write_outputs(out: Path, result: dict[str, Any], studies: list[dict[str, Any]]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    text = sensitivity_markdown(result, studies)
    blob = json.dumps(nan_to_none(result), indent=1, allow_nan=False)
    with contextlib.ExitStack() as stack:
        tmp = {n: stack.enter_context(atomic_path(out / n, suffix=Path(n).suffix))
               for n in SENSITIVITY_FILES}
        tmp["sensitivity.json"].write_text(blob, encoding="utf-8")
        tmp["sensitivity.md"].write_text(text, encoding="utf-8")
        fig = plot_indices(studies, plt)
        try:
            fig.savefig(tmp["sensitivity.png"], dpi=90)
        finally:
            plt.close(fig)


def _fmt(v: float, unit: str) -> str:
    if unit == "s":
        return f"{1000 * v:g} ms"
    if unit == "m" and v < 0.1:
        return f"{1000 * v:g} mm"
    if unit == "kg":
        return f"{v:,.0f} kg"
    return f"{v:g} {unit}"


def sensitivity_markdown(result: dict[str, Any], studies: list[dict[str, Any]]) -> str:
    """The study as Markdown: method, inputs, indices, error figures and checks, cost."""
    s = result["settings"]
    lines = ["# Sensitivity to the bus as built", ""]
    if result.get("command"):
        lines += [f"Regenerate: `{result['command']}`", ""]
    lines += [
        "Sobol indices of each controller's W_k change against passive (and of its "
        "wheel-load change), in points, over the realism parameters of the env, each "
        f"uniform on [{s['band'][0]:g}, {s['band'][1]:g}] x its `as_built` profile value, "
        "and the fleet's mass: one least-squares polynomial "
        "chaos expansion (uniform germ, Legendre, degree chosen by the corrected "
        "leave-one-out error) of the continuous inputs per actuator-delay level "
        f"({', '.join(map(str, s['delay_levels']))} control periods, equally likely), "
        "combined exactly. Each point: "
        f"{s['episodes_per_point']} episodes of the controller on that bus at that mass "
        f"(the same reset seeds at every point, evaluation seed index {s['seed']}) against "
        "passive on the same episodes. A model-based controller is designed for each "
        "point's bus; a learned policy runs as its `_as_built` policy where one is "
        "shipped. First order: the share of the variance that the input explains alone; "
        "total: with all its interactions.", ""]
    for st in studies:
        lines += _policy_lines(st)
    lines += ["![Sobol indices per controller](sensitivity.png)", ""]
    return "\n".join(lines)


def _policy_lines(st: dict[str, Any]) -> list[str]:
    ev = st["evaluations"]
    name = st["policy"] + (f" (runs as {st['policy_run']})" if st["policy_run"] != st["policy"]
                           else "")
    lines = [f"## {name}", "",
             f"W_k change over the inputs: mean {st['mean_points']:+.1f} points, std "
             f"{st['std_points']:.1f} (per delay level: " + ", ".join(
                 f"{d}: {v:+.1f}" for d, v in st["mean_points_per_delay"].items()) + "); "
             f"wheel-load change: mean {st['wheel_load']['mean_points']:+.1f}, std "
             f"{st['wheel_load']['std_points']:.1f}.", "",
             "| input | range | as built | W_k: first order | W_k: total "
             "| wheel load: first order | wheel load: total |",
             "|---|---|---|---|---|---|---|"]
    for p in st["parameters"]:
        n = p["name"]
        rng = (p["distribution"] if n in ("mass_kg", "actuator_delay_steps") else
               f"{_fmt(p['low'], p['unit'])} - {_fmt(p['high'], p['unit'])}")
        if n == "mass_kg":
            rng += f" ({_fmt(p['low'], 'kg')} - {_fmt(p['high'], 'kg')})"
        prof = ("fleet" if n == "mass_kg" else f"{p['profile']:g}"
                if n == "actuator_delay_steps" else _fmt(p["profile"], p["unit"]))
        wk, wl = st["indices"], st["wheel_load"]["indices"]
        lines.append(f"| {n} | {rng} | {prof} | {wk['first_order'][n]:.3f} | "
                     f"{wk['total'][n]:.3f} | {wl['first_order'][n]:.3f} | "
                     f"{wl['total'][n]:.3f} |")
    for n, why in st["left_out"].items():
        lines.append(f"| {n} | left out: {why} | | | | | |")
    e, ew = st["error"], st["wheel_load"]["error"]
    lines += ["",
              f"Error of the expansion (mean squared error / variance; 0 exact): W_k "
              f"leave-one-out {e['loo_error']:.3f} (corrected {e['corrected_loo_error']:.3f}), "
              f"at {len(e['checks'])} fresh direct evaluations {e['check_error']:.3f} (RMS "
              f"{e['check_rmse_points']:.2f} points, largest "
              f"{e['check_max_abs_error_points']:.2f}; "
              f"the outputs there spread {e['check_std_points']:.2f}); wheel load "
              f"leave-one-out {ew['loo_error']:.3f} (corrected {ew['corrected_loo_error']:.3f}), "
              f"fresh {ew['check_error']:.3f}. Degree per delay level: " + ", ".join(
                  f"{lv['actuator_delay_steps']}: {lv['degree']} ({lv['terms']} terms)"
                  for lv in st["pce"]["levels"][OUTPUTS[0]]) + " (W_k), " + ", ".join(
                  f"{lv['actuator_delay_steps']}: {lv['degree']}"
                  for lv in st["pce"]["levels"][OUTPUTS[1]]) + " (wheel load)."]
    if max(e["corrected_loo_error"], e["check_error"]) > 0.1:
        lines += ["", "The expansion leaves more than 10 % of the W_k variance unexplained: "
                  "read the indices as rough (more points: `--samples`)."]
    lines += ["", "| delay | " + " | ".join(e["checks"][0]["inputs"]) + " | direct | PCE |",
              "|---|" + "---|" * (len(e["checks"][0]["inputs"]) + 2)]
    for c in e["checks"]:
        lines.append(f"| {c['actuator_delay_steps']} | " + " | ".join(
            f"{v:,.0f}" if n == "mass_kg" else f"{v:.3g}" for n, v in c["inputs"].items())
            + f" | {c['direct']:+.2f} | {c['pce']:+.2f} |")
    lines += ["", f"Cost: {ev['points']} points ({ev['fit_points']} fit, "
              f"{ev['check_points']} checks) x {ev['episodes_per_point']} episodes, "
              f"{ev['controller_episodes']} controller and {ev['passive_episodes']} passive "
              f"episodes ({ev['reused_points']} points reused from an earlier run), "
              f"{st['wall_s']:.0f} s.", ""]
    return lines


def plot_indices(studies: list[dict[str, Any]], plt: Any) -> Any:
    """First-order (solid) and total (light) indices per input and controller, W_k change
    and wheel-load change."""
    names: list[str] = []
    for st in studies:
        for p in st["parameters"]:
            if p["name"] not in names:
                names.append(p["name"])
    n, m = len(names), len(studies)
    fig, axes = plt.subplots(1, 2, figsize=(12, 1.5 + 0.45 * n * max(1, m) ** 0.5),
                             sharey=True)
    y = np.arange(n)[::-1]
    h = 0.8 / max(1, m)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, key, title in ((axes[0], None, "W_k change"),
                           (axes[1], "wheel_load", "wheel-load change")):
        for k, st in enumerate(studies):
            ind = st["indices"] if key is None else st[key]["indices"]
            tot = np.array([ind["total"].get(nm, 0.0) for nm in names])
            first = np.array([ind["first_order"].get(nm, 0.0) for nm in names])
            off = y + 0.4 - h * (k + 0.5)
            c = colors[k % len(colors)]
            ax.barh(off, tot, height=h, color=c, alpha=0.35)
            ax.barh(off, first, height=h, color=c, alpha=0.9, label=st["policy"])
        ax.set(xlim=(0, 1), xlabel=f"Sobol index of the {title} (solid: first order, "
                                   "light: total)")
        ax.grid(axis="x", alpha=0.3)
    axes[0].set_yticks(y, names, fontsize=8)
    axes[1].legend(fontsize=8, loc="best")
    fig.tight_layout()
    return fig
