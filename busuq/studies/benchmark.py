"""The control benchmark: every controller on the same evaluation episodes, with intervals.

:func:`run_benchmark` evaluates every controller of :data:`busuq.controllers.CONTROLLERS`
(each preview controller once per preview mode, the LQR and the LQG also scheduled on the
mass estimate: :data:`DEFAULT_DESIGN_MASSES`) and every shipped policy
(:func:`busuq.evaluation.shipped_policies`) on the same episodes: the reset seeds
``EVAL_SEED_BASE + 1000 seed + j`` of :func:`busuq.evaluation.eval_seeds`, so mass, road
class, speed and road of episode ``j`` are the same for every controller, whatever its
action mode, preview or observation (the env draws them before and independently of
those settings; checked here on every run). Against the passive damper on those episodes
it reports, per controller:

- W_k RMS and its change ``mean(ctrl) / mean(passive) - 1`` with a 95 % paired bootstrap
  interval (BCa; :func:`busuq.intervals.paired_change_interval`), or, for a policy with
  several training runs, the two-stage bootstrap over runs and episodes
  (:func:`busuq.intervals.hierarchical_change_interval`);
- the same for the wheel-load RMS;
- stroke use: mean deflection RMS and the largest ``|d|`` of all episodes, as fractions
  of ``stroke_limit_m``;
- energy (active controllers): mean absolute actuator power and RMS force
  (:data:`busuq.evaluation.EXTRA_METRICS`);
- terminations (episodes that hit a bump stop or lifted a wheel);
- per mass decile (the episodes ranked by mass and split into ten equal groups) the
  changes and their intervals, and the worst decile;
- the controller's cost: microseconds of ``predict`` per bus-step, with the env's
  ``step`` per bus-step beside it, both measured in the same run.

Outputs in ``out_dir``: ``benchmark.json``, ``report.md`` (the ranked table and the
per-decile table), ``improvement.png`` and ``deciles.png``, written together at the end
(nothing of them is left if anything fails), and ``runs/LABEL.json``, one per controller
(its per-episode values, written atomically as each finishes): a later run with the same
settings, the same controller, env and distribution code and data and the same policy
files reuses them (resumable). ``busuq evaluate --study benchmark --out DIR`` runs it.

Several buses (``realisms=["ideal", "as_built"]``, ``--realism ideal,as_built``): the same
episodes on each bus, the rows of each (:func:`benchmark_entries` with ``realism``: on the
bus as built the model-based controllers designed for it and their ideal designs, a learned
policy ``NAME`` as ``NAME_as_built`` where that is shipped), each bus's ranked table, and
each row's reality gap (:func:`reality_gap`: its change on the other bus minus its change
on the ideal bus, paired over the episodes). Files :func:`benchmark_files`; run files
``runs/<realism>/LABEL.json`` beside the ideal bus's ``runs/LABEL.json``.

On Dask (``workers`` / ``scheduler`` / ``client``, :func:`busuq.uq.dask_client`) each row
of each bus is a task and its run file is written as it arrives; every row runs on one BLAS
thread, so the numbers are the serial run's bit for bit.
"""

from __future__ import annotations

import contextlib
import hashlib
import inspect
import itertools
import json
import os
import re
import sys
import time
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from busuq.evaluation import (
    EXTRA_METRICS,
    METRICS,
    check_options,
    controller_options,
    eval_seeds,
    evaluate_policy,
    one_blas_thread,
    policy_path,
    policy_runs,
    resolve_policy,
    shipped_policies,
)
from busuq.intervals import (
    Interval,
    hierarchical_change_interval,
    hierarchical_gap_interval,
    paired_change_interval,
    paired_gap_interval,
)
from busuq.utils.atomic import atomic_open, atomic_path, jsonable
from busuq.utils.validation import check_choice, check_count, check_number

__all__ = ["BENCHMARK_FILES", "DEFAULT_DESIGN_MASSES", "DEFAULT_EPISODES", "DEFAULT_PREVIEWS",
           "DEFAULT_SEED", "Entry",
           "benchmark_entries", "benchmark_markdown", "decile_groups", "observed_inputs",
           "run_benchmark"]

#: Episodes per controller by default.
DEFAULT_EPISODES = 512
#: Evaluation seed index by default (the docs' ``busuq evaluate --policy P --seed 1``).
DEFAULT_SEED = 1
#: Preview modes a preview controller (one whose own default is a preview) is run with by
#: default, each its own row.
DEFAULT_PREVIEWS = ("lookahead", "wheelbase")
#: Design masses a controller is run with by default besides its own (each its own row):
#: the LQR and the LQG scheduled on the mass estimate, which a bus with the mass estimator
#: can run (:mod:`busuq.controllers.scheduling`).
DEFAULT_DESIGN_MASSES: dict[str, tuple[str, ...]] = {"lqr": ("estimate",),
                                                     "lqg": ("estimate",)}
#: The files :func:`run_benchmark` writes together at the end.
BENCHMARK_FILES = ("benchmark.json", "report.md", "improvement.png", "deciles.png")
#: Mass groups of the per-decile statistics (each needs 2 episodes for an interval).
DECILES = 10
#: The reference controller.
REFERENCE = "passive"
#: Version of the per-controller run files (a change invalidates them).
_RUN_FORMAT = 2


@dataclass(frozen=True)
class Entry:
    """One row of the benchmark.

    Attributes:
        label: the row's name, e.g. ``preview_lqr[wheelbase]``.
        policy: the controller's name, a shipped policy's name or a policy path.
        options: the controller's options (``preview``, ``design_mass``, ...).
        runs: the training runs of a learned policy (one path each); empty for a
            controller.
        realism: the bus the row runs on (the env's ``realism`` profile).
        variant_of: for a model-based controller's ideal design on a bus other than the
            ideal one (a default row there), the label of the row designed for that bus
            (``lqr[ideal design]`` is a variant of ``lqr``); else None.
    """

    label: str
    policy: str
    options: dict[str, Any] = field(default_factory=dict)
    runs: tuple[str, ...] = ()
    realism: str = "ideal"
    variant_of: str | None = None

    @property
    def kind(self) -> str:
        """``"learned"`` or ``"controller"``."""
        return "learned" if self.runs else "controller"


def _unique(seq: Sequence[Any]) -> list[Any]:
    out: list[Any] = []
    for v in seq:
        if v not in out:
            out.append(v)
    return out


def check_realism(realism: str) -> str:
    """``realism``: one of the env's realism profiles (:data:`REALISMS`)."""
    from busuq.envs.settings import REALISMS

    return check_choice("realism", realism, REALISMS)


def bus_policy(name: str, realism: str, shipped: dict[str, Path] | None = None) -> str:
    """The policy that row ``name`` runs on the bus ``realism``: the shipped
    ``NAME_<realism>`` (trained for that bus) where ``name`` is a shipped policy and that
    exists, else ``name`` itself (controllers and the ideal bus: always ``name``)."""
    shipped = shipped_policies() if shipped is None else shipped
    if realism == "ideal" or name not in shipped:
        return name
    twin = f"{name}_{realism}"
    return twin if twin in shipped else name


def _bus_variant_base(name: str, shipped: dict[str, Path]) -> str | None:
    """``NAME`` where ``name`` is a shipped ``NAME_<realism>`` and ``NAME`` is shipped."""
    from busuq.envs.settings import REALISMS

    for r in REALISMS:
        suffix = f"_{r}"
        if r != "ideal" and name.endswith(suffix) and name[:-len(suffix)] in shipped:
            return name[:-len(suffix)]
    return None


def _controller_entries(name: str, cls: type, previews: Sequence[str] | None,
                        preview_distance_m: float | None, preview_points: int | None,
                        design_masses: Sequence[str] | None, used: set[str],
                        design_realisms: Sequence[str] | None = None,
                        realism: str = "ideal") -> list[Entry]:
    taken = controller_options(cls)
    empty = inspect.Parameter.empty
    modes: list[str | None] = [None]
    own_mode = taken.get("preview", empty)
    if "preview" in taken:
        if previews:
            modes = list(previews)
        elif own_mode == "none":  # previews if asked to: run as designed
            modes = ["none"]
        else:  # a preview controller: its own mode and the others of DEFAULT_PREVIEWS
            modes = _unique(([own_mode] if own_mode is not empty else [])
                            + list(DEFAULT_PREVIEWS))
        used.add("preview")
    masses: list[str | None] = [None]
    own_mass = taken.get("design_mass", empty)
    if "design_mass" in taken and design_masses:
        masses = list(design_masses)
        used.add("design_mass")
    elif "design_mass" in taken:  # its own, and the defaults' other rows
        masses += [m for m in DEFAULT_DESIGN_MASSES.get(name, ()) if m != own_mass]
    realisms: list[str | None] = [None]
    if "design_realism" in taken and design_realisms:
        realisms = list(design_realisms)
        used.add("design_realism")
    elif "design_realism" in taken and realism != "ideal":
        realisms = [None, "ideal"]  # the design for this bus, and the ideal design on it
    out = []
    for mode, mass, design in itertools.product(modes, masses, realisms):
        opts: dict[str, Any] = {}
        parts: list[str] = []
        if mode is not None:
            opts["preview"] = mode
            if mode != own_mode:
                parts.append(mode)
            if (mode == "lookahead" and preview_distance_m is not None
                    and "preview_distance_m" in taken):
                opts["preview_distance_m"] = preview_distance_m
                parts.append(f"{preview_distance_m:g} m")
                used.add("preview_distance_m")
            if (mode != "none" and preview_points is not None
                    and "preview_points" in taken):
                opts["preview_points"] = preview_points
                parts.append(f"{preview_points} points")
                used.add("preview_points")
        if mass is not None:
            opts["design_mass"] = mass
            if mass != own_mass:
                parts.append(f"{mass} mass")
        base = f"{name}[{', '.join(parts)}]" if parts else name
        if design is not None:
            opts["design_realism"] = design
            parts.append(f"{design} design")
        label = f"{name}[{', '.join(parts)}]" if parts else name
        variant = base if design is not None and not design_realisms else None
        out.append(Entry(label, name, opts, realism=realism, variant_of=variant))
    return out


def benchmark_entries(policies: Sequence[str] | None = None, *,
                      previews: Sequence[str] | None = None,
                      preview_distance_m: float | None = None,
                      preview_points: int | None = None,
                      design_masses: Sequence[str] | None = None,
                      design_realisms: Sequence[str] | None = None,
                      realism: str = "ideal") -> list[Entry]:
    """The benchmark's rows on one bus: every named controller (with its option variants)
    and policy.

    Args:
        policies: controller names, shipped policy names or policy paths; default every
            controller of :data:`~busuq.controllers.CONTROLLERS` and every shipped policy.
            ``passive`` (the reference) is always first.
        previews: preview modes for the controllers that take ``preview`` (one row each);
            default: a controller whose own default is a preview gets a row for it and
            for each other mode of :data:`DEFAULT_PREVIEWS` (``preview_lqr``,
            ``preview_lqr[wheelbase]``), one whose default is ``"none"`` (a controller
            that can use a preview, such as an MPC) one row without.
        preview_distance_m: look-ahead range for the ``lookahead`` rows (default: the
            controller's own).
        preview_points: preview points for the preview rows (default: the controller's own).
        design_masses: design masses for the controllers that take ``design_mass`` (one row
            each; default: the controller's own, and for a controller of
            :data:`DEFAULT_DESIGN_MASSES` also those, ``lqr[estimate mass]``).
        design_realisms: what the controllers that take ``design_realism`` are designed
            for (one row each, ``lqr[ideal design]``); default: the bus they run on, and
            on a bus other than the ideal one also the ideal design (``lqr[ideal design]``,
            :attr:`Entry.variant_of` ``lqr``: what modelling the bus buys).
        realism: the bus (the env's ``realism`` profile, :data:`REALISMS`). On a bus
            other than the ideal one, a shipped policy ``NAME`` runs as
            ``NAME_<realism>`` (the policy trained for that bus, e.g.
            ``semi_active_as_built``) where that is shipped, else as ``NAME``; its row keeps
            the label ``NAME``. Shipped policies named ``NAME_<realism>`` are not rows of
            their own by default when ``NAME`` is one.

    Returns:
        The rows (labels are unique: the name, and in brackets each option that differs
        from the controller's default).

    Raises:
        ValueError: a bad option value, an unknown name, or an option no selected
            controller takes.
    """
    from busuq.controllers import CONTROLLERS

    for v in previews or ():
        check_options({"preview": v})
    for v in design_masses or ():
        check_options({"design_mass": v})
    for v in design_realisms or ():
        check_options({"design_realism": v})
    check_realism(realism)
    if preview_distance_m is not None:
        check_options({"preview_distance_m": preview_distance_m})
    if preview_points is not None:
        check_options({"preview_points": preview_points})
    shipped = shipped_policies()
    # "default" names a shipped policy's folder a second time
    chosen = (list(policies) if policies is not None
              else [*CONTROLLERS, *(k for k in shipped if k != "default"
                                    and _bus_variant_base(k, shipped) is None)])
    if not chosen:
        raise ValueError("policies=[] is empty; name at least one controller")
    twice = sorted({x for x in chosen if chosen.count(x) > 1})
    if twice:
        raise ValueError(f"policies: {twice} named more than once")
    chosen = _unique([REFERENCE, *chosen])
    used: set[str] = set()
    out: list[Entry] = []
    for name in chosen:
        if name in CONTROLLERS:
            out += _controller_entries(name, CONTROLLERS[name], previews, preview_distance_m,
                                       preview_points, design_masses, used, design_realisms,
                                       realism)
            continue
        path = policy_path(name, shipped)
        if path is None:
            raise ValueError(f"policies: {name!r} is neither a controller "
                             f"{sorted(CONTROLLERS)}, a shipped policy {sorted(shipped)}, "
                             "nor an existing path")
        label = name if name in shipped else path.name
        run_as = bus_policy(name, realism, shipped)
        runs = tuple(str(r) for r in policy_runs(policy_path(run_as, shipped)))
        out.append(Entry(label, run_as, {}, runs, realism=realism))
    given = {"preview": ("previews", previews),
             "preview_distance_m": ("preview_distance_m", preview_distance_m),
             "preview_points": ("preview_points", preview_points),
             "design_mass": ("design_masses", design_masses),
             "design_realism": ("design_realisms", design_realisms)}
    for key, (arg, value) in given.items():
        if value not in (None, (), []) and key not in used:
            raise ValueError(f"{arg}={value!r} is given but no selected controller takes "
                             f"{key} "
                             f"(benchmark rows: {[e.label for e in out]})")
    labels = [e.label for e in out]
    dup = sorted({x for x in labels if labels.count(x) > 1})
    if dup:
        raise ValueError(f"policies: duplicate benchmark rows {dup}")
    return out


def decile_groups(mass_kg: NDArray, groups: int = DECILES) -> list[NDArray[np.int_]]:
    """The episodes ranked by mass (ties by episode order) in ``groups`` near-equal groups."""
    m = np.asarray(mass_kg, float)
    check_count("groups", groups, 1, max(1, m.size))
    return np.array_split(np.argsort(m, kind="stable"), groups)


# ----------------------------------------------------------------------------- runs
_CODE_HASH: str | None = None


def _source_files() -> list[Path]:
    """Every Python and C source of busuq (the application, the env, the UQ and the
    estimation packages, wherever they are installed) and the shipped mass distributions:
    all a benchmark row can depend on, so no dependency is left out by a list of names."""
    import busuq
    import busuq.envs
    import busuq.estimation
    import busuq.uq
    from busuq.assets import ROOT as ASSETS

    files: set[Path] = set()
    for mod in (busuq, busuq.envs, busuq.uq, busuq.estimation):
        root = Path(mod.__file__).resolve().parent
        files |= {p for p in root.rglob("*") if p.suffix in (".py", ".c") and p.is_file()}
    files |= set((ASSETS / "distributions").glob("*.json"))
    return sorted(files)


def _code_hash() -> str:
    """sha256 of :func:`_source_files`: a run file from other code or data is not reused."""
    global _CODE_HASH
    if _CODE_HASH is None:
        h = hashlib.sha256()
        for src in _source_files():
            h.update(src.name.encode())
            h.update(src.read_bytes())
        _CODE_HASH = h.hexdigest()
    return _CODE_HASH


def _files_hash(paths: Sequence[str]) -> str:
    h = hashlib.sha256()
    for p in paths:
        root = Path(p)
        zip_path = root / "model.zip" if root.is_dir() else root
        for f in (zip_path, zip_path.with_name("policy.pt"), zip_path.with_name("config.json")):
            h.update(f.read_bytes() if f.exists() else b"")
    return h.hexdigest()


def _slug(label: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "-", label).strip("-") or "run"


def _jsonable(v: Any) -> Any:
    """JSON types (:func:`busuq.utils.atomic.jsonable`); a non-finite number is an error
    (a row's metric must exist)."""
    return jsonable(v, non_finite="raise")


class _Progress:
    """Forwards a run's progress (episodes, in fractions) to the bar in whole episodes."""

    def __init__(self, bar: Any, total: int) -> None:
        self.bar, self.total, self.done, self.sent = bar, int(total), 0.0, 0

    def __call__(self, episodes: float) -> None:
        self.done = min(float(self.total), self.done + episodes)
        whole = int(self.done) - self.sent
        if whole > 0:
            self.bar.update(whole)
            self.sent += whole

    def finish(self) -> None:
        """The run is over: the rest of its episodes."""
        if self.sent < self.total:
            self.bar.update(self.total - self.sent)
            self.sent = self.total


def _evaluate_entry(entry: Entry, seeds: list[int], overrides: dict[str, Any],
                    batch_size: int, bar: Any) -> dict[str, Any]:
    """Evaluate one row (each training run of a learned policy) on ``seeds``, on one BLAS
    thread (:func:`busuq.evaluation.one_blas_thread`: the same bits serially and on Dask)."""
    with one_blas_thread():
        return _evaluate_runs(entry, seeds, overrides, batch_size, bar)


def _evaluate_runs(entry: Entry, seeds: list[int], overrides: dict[str, Any],
                   batch_size: int, bar: Any) -> dict[str, Any]:
    sources = list(entry.runs) if entry.runs else [entry.policy]
    runs = []
    env_kw: dict[str, Any] | None = None
    for src in sources:
        policy, kw = resolve_policy(src, **entry.options)
        if env_kw is not None and kw != env_kw:
            raise ValueError(f"{entry.label}: its training runs use different env settings "
                             f"({env_kw} and {kw}); they cannot be pooled")
        env_kw = kw
        t0 = time.perf_counter()
        prog = None if bar is None else _Progress(bar, len(seeds))
        res = evaluate_policy(policy, seeds=seeds, env_kwargs={**kw, **overrides},
                              batch_size=batch_size, progress=prog)
        if prog is not None:
            prog.finish()
        runs.append({"run": Path(src).name if entry.runs else entry.policy,
                     "per_episode": res["per_episode"], "mass_kg": res["mass_kg"],
                     "speed_mps": res["speed_mps"], "road_class": res["road_class"],
                     "terminated": res["terminated"], "timing": res["timing"],
                     "wall_s": time.perf_counter() - t0})
    from busuq.envs.settings import EnvSettings

    settings = EnvSettings.from_kwargs(**{**(env_kw or {}), **overrides})
    return {"label": entry.label, "policy": entry.policy, "options": entry.options,
            "kind": entry.kind, "realism": settings.realism, "variant_of": entry.variant_of,
            "env_kwargs": env_kw, "action_mode": settings.action_mode,
            "stroke_limit_m": settings.stroke_limit_m, "runs": runs}


def _check_paired(run: dict[str, Any], ref: dict[str, Any], label: str) -> None:
    """Every run must have drawn the reference's episodes (mass, class, speed)."""
    same = (np.array_equal(np.asarray(run["mass_kg"]), np.asarray(ref["mass_kg"]))
            and np.array_equal(np.asarray(run["speed_mps"]), np.asarray(ref["speed_mps"]))
            and list(run["road_class"]) == list(ref["road_class"]))
    if not same:
        raise RuntimeError(f"{label}: its episodes differ from passive's on the same reset "
                           "seeds (mass, road class or speed); the comparison is not paired")


# ----------------------------------------------------------------------------- statistics
def observed_inputs(env_kwargs: dict[str, Any] | None) -> str:
    """What a controller observes, from the env keywords it runs with.

    ``sensors`` (the 20 sensor channels), ``full state*`` (the state and the road under
    the wheels), ``true mass*`` or ``mass estimate`` (with its error's std), ``preview``
    (the road ahead, or the wheelbase preview; ``camera preview NEAR-FAR m`` where the
    look-ahead window starts ahead of the bumper or reports late); ``*`` marks privileged
    inputs, which a bus does not measure as such.
    """
    from busuq.envs.settings import EnvSettings

    s = EnvSettings.from_kwargs(**dict(env_kwargs or {}))
    parts = ["full state*" if s.observe_full_state else "sensors"]
    if s.observe_mass:
        parts.append("true mass*" if s.mass_noise_std_kg == 0 else
                     f"mass estimate ({s.mass_noise_std_kg:g} kg)")
    mode = s.preview
    if mode != "none":
        near, far = s.preview_range_m
        latency = s.preview_latency_applied_s
        camera = mode == "lookahead" and (near > 0 or latency > 0)
        what = (f"camera preview {near:g}-{far:g} m" if camera else
                f"preview {s.preview_distance_m:g} m" if mode == "lookahead"
                else "wheelbase preview")
        extra = ([f"noise {1000 * s.preview_noise_std_m:g} mm"] if s.preview_noise_std_m
                 else []) + ([f"latency {1000 * latency:g} ms"] if latency else [])
        parts.append(what + (f" ({', '.join(extra)})" if extra else ""))
    return " + ".join(parts)


def _interval(x: NDArray, ref: NDArray, rng: np.random.Generator, n_resamples: int,
              confidence: float) -> Interval:
    if x.shape[0] == 1:
        return paired_change_interval(x[0], ref, rng=rng, n_resamples=n_resamples,
                                      confidence=confidence)
    return hierarchical_change_interval(x, ref, rng=rng, n_resamples=n_resamples,
                                        confidence=confidence)


def _row_stats(row: dict[str, Any], ref: dict[str, Any], groups: list[NDArray],
               n_resamples: int, confidence: float, bootstrap_seed: int) -> dict[str, Any]:
    per = {m: np.array([r["per_episode"][m] for r in row["runs"]], float)
           for m in (*METRICS, *EXTRA_METRICS)}  # (runs, episodes)
    pref = {m: np.asarray(ref["per_episode"][m], float) for m in METRICS}
    rng = np.random.default_rng([bootstrap_seed, zlib.crc32(row["label"].encode())])
    wk, wl = per["wk_accel_rms_mps2"], per["wheel_load_rms_n"]
    pwk, pwl = pref["wk_accel_rms_mps2"], pref["wheel_load_rms_n"]
    is_ref = row["label"] == REFERENCE
    zero = Interval(0.0, 0.0, 0.0, confidence, "reference", 0)

    def iv(x: NDArray, r: NDArray) -> dict[str, float]:
        return (zero if is_ref else _interval(x, r, rng, n_resamples, confidence)).to_dict()

    deciles = []
    for g in groups:
        deciles.append({"wk_accel_rms_mps2": float(wk[:, g].mean()),
                        "wk_change_vs_passive": iv(wk[:, g], pwk[g]),
                        "wheel_load_change_vs_passive": iv(wl[:, g], pwl[g])})
    worst = int(np.argmax([d["wk_change_vs_passive"]["value"] for d in deciles]))
    stroke = row["stroke_limit_m"]
    timing = [r["timing"] for r in row["runs"]]
    bus_steps = sum(t["bus_steps"] for t in timing)
    predict_us = 1e6 * sum(t["predict_s"] for t in timing) / bus_steps
    step_us = 1e6 * sum(t["step_s"] for t in timing) / bus_steps
    active = row["action_mode"] == "active"
    out: dict[str, Any] = {
        "label": row["label"], "policy": row["policy"], "options": row["options"],
        "kind": row["kind"], "action_mode": row["action_mode"], "env_kwargs": row["env_kwargs"],
        "realism": row["realism"], "variant_of": row["variant_of"],
        "inputs": observed_inputs({**(row["env_kwargs"] or {}), "realism": row["realism"]}),
        "training_runs": len(row["runs"]) if row["kind"] == "learned" else 0,
        "metrics": {m: float(per[m].mean()) for m in METRICS},
        "wk_accel_rms_mps2": float(wk.mean()),
        "wk_change_vs_passive": iv(wk, pwk),
        "wheel_load_rms_n": float(wl.mean()),
        "wheel_load_change_vs_passive": iv(wl, pwl),
        "stroke": {"deflection_rms_m": float(per["deflection_rms_m"].mean()),
                   "rms_fraction": float(per["deflection_rms_m"].mean() / stroke),
                   "max_fraction": float(per["deflection_max_m"].max() / stroke)},
        "energy": ({"actuator_power_w": float(per["actuator_power_w"].mean()),
                    "actuator_force_rms_n": float(per["actuator_force_rms_n"].mean())}
                   if active else None),
        "terminations": int(sum(int(np.sum(r["terminated"])) for r in row["runs"])),
        "deciles": deciles,
        "worst_decile": {"decile": worst + 1, **{k: deciles[worst][k] for k in (
            "wk_change_vs_passive", "wheel_load_change_vs_passive")}},
        "cost": {"predict_us_per_bus_step": predict_us, "env_step_us_per_bus_step": step_us,
                 "predict_to_step_ratio": predict_us / step_us if step_us > 0 else None},
        "interval": ("reference" if is_ref else "paired BCa bootstrap over episodes"
                     if wk.shape[0] == 1 else
                     f"two-stage bootstrap over {wk.shape[0]} training runs, then episodes"),
        "wall_s": float(sum(r["wall_s"] for r in row["runs"])),
        "cached": bool(row.get("cached", False)),
    }
    if row["kind"] == "learned":
        out["per_run"] = [{"run": r["run"],
                           "wk_change_vs_passive": float(np.mean(
                               r["per_episode"]["wk_accel_rms_mps2"]) / pwk.mean() - 1.0),
                           "wheel_load_change_vs_passive": float(np.mean(
                               r["per_episode"]["wheel_load_rms_n"]) / pwl.mean() - 1.0)}
                          for r in row["runs"]]
    return out


# ----------------------------------------------------------------------------- driver
@dataclass(frozen=True)
class _Unit:
    """One row on one bus: what is evaluated, with which env keywords, and its run file."""

    entry: Entry
    overrides: dict[str, Any]
    path: Path
    key: dict[str, Any]


def _units(entries: dict[str, list[Entry]], settings: dict[str, Any],
           overrides: dict[str, Any], run_dir: Path) -> list[_Unit]:
    """The evaluation units, bus by bus: ``runs/LABEL.json`` on the ideal bus,
    ``runs/<realism>/LABEL.json`` on another."""
    out = []
    for realism, rows in entries.items():
        env = {**overrides, "realism": realism}
        folder = run_dir if realism == "ideal" else run_dir / realism
        for e in rows:
            key = {"format": _RUN_FORMAT, **settings, "env_overrides": env, "policy": e.policy,
                   "options": e.options, "code": _code_hash(),
                   "files": _files_hash(e.runs) if e.runs else None}
            out.append(_Unit(e, env, folder / f"{_slug(e.label)}.json", _jsonable(key)))
    return out


def _cached_row(unit: _Unit) -> dict[str, Any] | None:
    """The row saved in the unit's run file by a run with the same key, else None."""
    if not unit.path.exists():
        return None
    try:
        saved = json.loads(unit.path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not (isinstance(saved, dict) and saved.get("key") == unit.key):
        return None
    row = saved["row"]
    row["cached"] = True
    return row


def _save_row(unit: _Unit, row: dict[str, Any]) -> None:
    with atomic_open(unit.path) as fh:
        json.dump({"key": unit.key, "row": row}, fh, allow_nan=False)


def _evaluate_units(units: list[_Unit], seeds: list[int], batch_size: int, resume: bool,
                    bar: Any, dask: dict[str, Any] | None) -> list[dict[str, Any]]:
    """Every unit's row: from its run file (``resume``), else evaluated, serially in order
    or on Dask (``dask``: the keywords of :func:`busuq.uq.dask_client`), each run file
    written as its row arrives, so that a run killed midway resumes from the rows done."""
    rows: list[dict[str, Any] | None] = [None] * len(units)
    todo = []
    for i, u in enumerate(units):
        rows[i] = _cached_row(u) if resume else None
        if rows[i] is None:
            todo.append(i)
        elif bar is not None:
            bar.update(len(seeds) * max(1, len(u.entry.runs)))
    if dask is None:
        for i in todo:
            u = units[i]
            if bar is not None:
                bar.set_postfix_str(u.entry.label if u.entry.realism == "ideal"
                                    else f"{u.entry.label} ({u.entry.realism})")
            rows[i] = _jsonable(_evaluate_entry(u.entry, seeds, u.overrides, batch_size, bar))
            _save_row(u, rows[i])
        return rows  # type: ignore[return-value]
    import uuid

    from distributed import as_completed

    from busuq.uq import dask_client

    token = uuid.uuid4().hex[:8]  # task keys only; never affects the numbers
    with dask_client(**dask) as client:
        futures = {client.submit(_evaluate_entry, units[i].entry, seeds, units[i].overrides,
                                 batch_size, None, key=f"busuq-benchmark-{token}-{i:04d}",
                                 pure=False): i for i in todo}
        for fut in as_completed(futures):
            i = futures[fut]
            rows[i] = _jsonable(fut.result())  # re-raises a row's error here
            _save_row(units[i], rows[i])
            if bar is not None:
                bar.update(len(seeds) * max(1, len(units[i].entry.runs)))
    return rows  # type: ignore[return-value]


def check_realisms(realisms: Sequence[str] | None) -> list[str]:
    """The buses of a benchmark (default ``["ideal"]``): realism profiles, each once."""
    if realisms is None:
        return ["ideal"]
    out = [check_realism(r) for r in realisms]
    if not out:
        raise ValueError("realisms=[] is empty; name at least one of the env's realism "
                         "profiles")
    twice = sorted({r for r in out if out.count(r) > 1})
    if twice:
        raise ValueError(f"realisms: {twice} named more than once")
    return out


def run_benchmark(out_dir: str | Path, *, policies: Sequence[str] | None = None,
                  realisms: Sequence[str] | None = None,
                  episodes: int = DEFAULT_EPISODES, seed: int = DEFAULT_SEED,
                  duration_s: float | None = None, previews: Sequence[str] | None = None,
                  preview_distance_m: float | None = None, preview_points: int | None = None,
                  design_masses: Sequence[str] | None = None,
                  design_realisms: Sequence[str] | None = None, batch_size: int = 256,
                  n_resamples: int = 10_000, confidence: float = 0.95,
                  bootstrap_seed: int = 0, resume: bool = True,
                  progress: bool = False, command: str | None = None,
                  workers: int | None = None, scheduler: str | None = None,
                  client: Any = None) -> dict[str, Any]:
    """Run the control benchmark and write its files (see the module docstring).

    Args:
        out_dir: the output folder.
        policies, previews, preview_distance_m, preview_points, design_masses,
            design_realisms: the rows (:func:`benchmark_entries`).
        realisms: the buses, the env's realism profiles (default ``["ideal"]``); with the
            ideal bus and another, the report places them side by side with each row's
            reality gap (:func:`reality_gap`).
        episodes: episodes per controller (the same for all; at least 20, two per mass
            decile).
        seed: evaluation seed index (reset seeds :func:`busuq.evaluation.eval_seeds`).
        duration_s: episode duration, s (default: the env's 10 s).
        batch_size: buses per vector env.
        n_resamples: bootstrap resamples per interval.
        confidence: the intervals' coverage.
        bootstrap_seed: seed of the bootstrap's generator (each row's generator is derived
            from it and the row's label, so a row's intervals do not depend on the others).
        resume: reuse ``runs/LABEL.json`` files of an earlier run with the same settings.
        progress: show a progress bar (stderr).
        command: the command line to print in the report.
        workers, scheduler, client: evaluate the rows on Dask
            (:func:`busuq.uq.dask_client`: a loopback cluster of ``workers`` processes, the
            scheduler at ``tcp://host:port``, or a given client), one task per row and bus;
            the numbers are the serial run's, bit for bit (the cost column is measured
            where each row ran).

    Returns:
        The contents of ``benchmark.json``.
    """
    from busuq.uq import check_dask

    check_count("episodes", episodes, 2 * DECILES)
    check_count("seed", seed, 0)
    check_count("batch_size", batch_size)
    check_count("n_resamples", n_resamples, 100)
    check_number("confidence", confidence, "", 0.0, 1.0, lo_open=True, hi_open=True)
    check_dask(workers, scheduler)
    buses = check_realisms(realisms)
    overrides: dict[str, Any] = {}
    if duration_s is not None:
        overrides["episode_duration_s"] = check_number("duration_s", duration_s, "s", 0.0,
                                                       600.0, lo_open=True)
    rows_kw = {"previews": previews, "preview_distance_m": preview_distance_m,
               "preview_points": preview_points, "design_masses": design_masses,
               "design_realisms": design_realisms}
    entries = {r: benchmark_entries(policies, **rows_kw, realism=r) for r in buses}
    out = Path(out_dir)
    seeds = eval_seeds(seed, episodes)
    settings = {"episodes": episodes, "seed": seed, "eval_seeds": [seeds[0], seeds[-1]],
                "env_overrides": overrides, "batch_size": batch_size}
    units = _units(entries, settings, overrides, out / "runs")
    dask = (None if workers is None and scheduler is None and client is None
            else {"workers": workers, "scheduler": scheduler, "client": client})
    t_start = time.perf_counter()
    bar = None
    if progress:
        from tqdm.auto import tqdm

        total = sum(episodes * max(1, len(u.entry.runs)) for u in units)
        bar = tqdm(total=total, desc="benchmark", unit="episode", file=sys.stderr,
                   dynamic_ncols=True)
    try:
        rows = _evaluate_units(units, seeds, batch_size, resume, bar, dask)
    finally:
        if bar is not None:
            bar.close()
    ref = rows[0]["runs"][0]
    for u, row in zip(units, rows, strict=True):
        for r in row["runs"]:
            _check_paired(r, ref, u.entry.label)
    groups = decile_groups(np.asarray(ref["mass_kg"]), DECILES)
    stats: dict[str, list[dict[str, Any]]] = {}
    for bus in buses:
        bus_rows = [row for u, row in zip(units, rows, strict=True) if u.entry.realism == bus]
        stats[bus] = _ranked([_row_stats(r, bus_rows[0]["runs"][0], groups, n_resamples,
                                         confidence, bootstrap_seed) for r in bus_rows])
    from busuq.envs.settings import EnvSettings

    masses = np.asarray(ref["mass_kg"], float)
    classes = [str(c) for c in ref["road_class"]]
    result: dict[str, Any] = {
        "study": "benchmark",
        "settings": {**settings,
                     "realisms": buses,
                     "duration_s": overrides.get("episode_duration_s",
                                                 EnvSettings().episode_duration_s),
                     "previews": list(previews) if previews else None,
                     "preview_distance_m": preview_distance_m,
                     "preview_points": preview_points,
                     "design_masses": list(design_masses) if design_masses else None,
                     "design_realisms": list(design_realisms) if design_realisms else None,
                     "n_resamples": n_resamples, "confidence": confidence,
                     "bootstrap_seed": bootstrap_seed},
        "reference": REFERENCE,
        "episodes": {"mean_mass_kg": float(masses.mean()),
                     "mass_range_kg": [float(masses.min()), float(masses.max())],
                     "road_classes": {c: classes.count(c) for c in sorted(set(classes))},
                     "speed_range_mps": [float(np.min(ref["speed_mps"])),
                                         float(np.max(ref["speed_mps"]))]},
        "deciles": {"mass_ranges_kg": [[float(masses[g].min()), float(masses[g].max())]
                                       for g in groups],
                    "episodes": [int(g.size) for g in groups]},
    }
    if len(buses) == 1:
        result["controllers"] = stats[buses[0]]
    else:
        result["buses"] = {bus: {"controllers": stats[bus]} for bus in buses}
        by_bus = {bus: [row for u, row in zip(units, rows, strict=True)
                        if u.entry.realism == bus] for bus in buses}
        if "ideal" in buses:
            result["reality_gap"] = {
                bus: reality_gap(by_bus["ideal"], by_bus[bus], stats["ideal"], stats[bus],
                                 bus=bus, n_resamples=n_resamples, confidence=confidence,
                                 bootstrap_seed=bootstrap_seed)
                for bus in buses if bus != "ideal"}
    result.update({"machine": {"cpu_count": os.cpu_count(),
                               "load_average_1min": float(os.getloadavg()[0])},
                   "wall_s": time.perf_counter() - t_start,
                   "executor": ("serial" if dask is None else
                                f"dask ({workers} workers)" if workers is not None else
                                "dask (scheduler)" if scheduler is not None else
                                "dask (client)"),
                   "command": command})
    _write_outputs(out, result)
    return result


def _ranked(stats: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The rows sorted by W_k change (ties by order), each with its ``rank``."""
    order = sorted(range(len(stats)),
                   key=lambda i: (stats[i]["wk_change_vs_passive"]["value"], i))
    ranked = [stats[i] for i in order]
    for k, st in enumerate(ranked):
        st["rank"] = k + 1
    return ranked


# ----------------------------------------------------------------------------- reality gap
def _per_run(row: dict[str, Any], metric: str) -> NDArray:
    return np.array([r["per_episode"][metric] for r in row["runs"]], float)


def _gap(a: dict[str, Any], ref_a: dict[str, Any], b: dict[str, Any], ref_b: dict[str, Any],
         metric: str, paired_runs: bool, rng: np.random.Generator, n_resamples: int,
         confidence: float) -> dict[str, float]:
    """change(b) - change(a) on the same episodes, with its interval."""
    xa, xb = _per_run(a, metric), _per_run(b, metric)
    ra = np.asarray(ref_a["runs"][0]["per_episode"][metric], float)
    rb = np.asarray(ref_b["runs"][0]["per_episode"][metric], float)
    if xa.shape[0] == 1 and xb.shape[0] == 1:
        iv = paired_gap_interval(xa[0], ra, xb[0], rb, rng=rng, n_resamples=n_resamples,
                                 confidence=confidence)
    else:
        iv = hierarchical_gap_interval(xa, ra, xb, rb, paired_runs=paired_runs, rng=rng,
                                       n_resamples=n_resamples, confidence=confidence)
    return iv.to_dict()


def reality_gap(base_rows: list[dict[str, Any]], rows: list[dict[str, Any]],
                base_stats: list[dict[str, Any]], stats: list[dict[str, Any]], *,
                bus: str = "as_built", n_resamples: int = 10_000, confidence: float = 0.95,
                bootstrap_seed: int = 0) -> dict[str, Any]:
    """Each row's change on another bus against its change on the ideal bus.

    Args:
        base_rows, rows: the evaluated rows (per-episode values) on the ideal bus and on
            the other bus, passive first in both, on the same episodes.
        base_stats, stats: their statistics (:func:`_row_stats`, ranked).
        bus: the other bus's name (the key of its values beside ``"ideal"``).
        n_resamples, confidence, bootstrap_seed: as for :func:`run_benchmark`.

    Returns:
        ``{"rows": [...], "ideal_design": [...]}``. ``rows``: every label on both buses
        (passive aside), in the other bus's rank order, with the policy run on each bus,
        ``designed_for_the_bus`` (a model-based controller designed for the bus it runs
        on), its rank on each bus among these rows, its changes on both (keys ``"ideal"``
        and ``bus``), and the gaps ``wk_gap`` and ``wheel_load_gap``:
        change on the other bus minus change on the ideal bus (fractions; x 100 = points;
        positive: worse on the other bus), with paired BCa intervals over the episodes, or
        the two-stage bootstrap for a learned policy of several runs (its runs paired
        where the same policy runs on both buses). ``ideal_design``: each model-based
        controller's ideal design on the other bus (:attr:`Entry.variant_of`), its gap
        against the row on the ideal bus, and ``modelling_buys``: its change minus the
        change of the design for that bus, on that bus (positive: the design that models
        the bus is better by that much).
    """
    base = {r["label"]: r for r in base_rows}
    other = {r["label"]: r for r in rows}
    bst = {c["label"]: c for c in base_stats}
    ost = {c["label"]: c for c in stats}
    ref_a, ref_b = base_rows[0], rows[0]
    pairs = [c["label"] for c in stats if c["label"] in base and c["label"] != REFERENCE]
    rank_a = {lab: k + 1 for k, lab in enumerate(
        sorted(pairs, key=lambda lab: (bst[lab]["wk_change_vs_passive"]["value"], lab)))}
    rank_b = {lab: k + 1 for k, lab in enumerate(pairs)}  # stats are ranked already

    def rng(label: str) -> np.random.Generator:
        return np.random.default_rng([bootstrap_seed, zlib.crc32(f"gap:{label}".encode())])

    from busuq.controllers import CONTROLLERS

    out_rows = []
    for lab in pairs:
        a, b = base[lab], other[lab]
        same = a["policy"] == b["policy"] and len(a["runs"]) == len(b["runs"])
        g = rng(lab)
        cls = CONTROLLERS.get(b["policy"]) if b["kind"] == "controller" else None
        designed = (cls is not None and "design_realism" in controller_options(cls)
                    and b["options"].get("design_realism") is None)
        out_rows.append({
            "label": lab, "kind": b["kind"], "action_mode": b["action_mode"],
            "policy": {"ideal": a["policy"], bus: b["policy"]},
            "same_policy": bool(same), "designed_for_the_bus": bool(designed),
            "training_runs": {"ideal": len(a["runs"]) if a["kind"] == "learned" else 0,
                              bus: len(b["runs"]) if b["kind"] == "learned" else 0},
            "rank": {"ideal": rank_a[lab], bus: rank_b[lab]},
            "wk_change_vs_passive": {"ideal": bst[lab]["wk_change_vs_passive"],
                                     bus: ost[lab]["wk_change_vs_passive"]},
            "wheel_load_change_vs_passive": {
                "ideal": bst[lab]["wheel_load_change_vs_passive"],
                bus: ost[lab]["wheel_load_change_vs_passive"]},
            "wk_gap": _gap(a, ref_a, b, ref_b, "wk_accel_rms_mps2", same, g, n_resamples,
                           confidence),
            "wheel_load_gap": _gap(a, ref_a, b, ref_b, "wheel_load_rms_n", same, g,
                                   n_resamples, confidence)})
    designs = []
    for c in stats:
        base_label = c.get("variant_of")
        if base_label is None or base_label not in base or base_label not in other:
            continue
        v, g = other[c["label"]], rng(c["label"])
        designs.append({
            "label": c["label"], "variant_of": base_label,
            "wk_change_vs_passive": c["wk_change_vs_passive"],
            "wk_change_of_the_design_for_the_bus": ost[base_label]["wk_change_vs_passive"],
            "wk_gap": _gap(base[base_label], ref_a, v, ref_b, "wk_accel_rms_mps2", True, g,
                           n_resamples, confidence),
            "modelling_buys": _gap(other[base_label], ref_b, v, ref_b, "wk_accel_rms_mps2",
                                   True, g, n_resamples, confidence)})
    return {"rows": out_rows, "ideal_design": designs}


def benchmark_files(realisms: Sequence[str] | None = None) -> tuple[str, ...]:
    """The files :func:`run_benchmark` writes together at the end: :data:`BENCHMARK_FILES`
    for one bus; for several ``benchmark.json``, ``report.md``, ``reality_gap.png`` and
    ``improvement_<realism>.png``, ``deciles_<realism>.png`` per bus."""
    buses = check_realisms(realisms)
    if len(buses) == 1:
        return BENCHMARK_FILES
    return ("benchmark.json", "report.md", *(("reality_gap.png",) if "ideal" in buses else ()),
            *(f"{kind}_{bus}.png" for bus in buses for kind in ("improvement", "deciles")))


def _bus_result(result: dict[str, Any], bus: str) -> dict[str, Any]:
    """One bus's part of a several-bus result, shaped as a one-bus result."""
    return {**{k: v for k, v in result.items() if k not in ("buses", "reality_gap")},
            "controllers": result["buses"][bus]["controllers"]}


def _write_outputs(out: Path, result: dict[str, Any]) -> None:
    """All of :func:`benchmark_files` or none: temporary files renamed at the end."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    buses = result["settings"]["realisms"]
    text = benchmark_markdown(result)
    blob = json.dumps(_jsonable(result), indent=1, allow_nan=False)
    figures: list[tuple[str, Callable[[Any], Any]]] = []
    if "buses" not in result:
        figures = [("improvement.png", lambda p: _plot_improvement(result, p)),
                   ("deciles.png", lambda p: _plot_deciles(result, p))]
    else:
        if "reality_gap" in result:
            figures.append(("reality_gap.png", lambda p: _plot_gap(result, p)))
        for bus in buses:
            one = _bus_result(result, bus)
            figures += [(f"improvement_{bus}.png",
                         lambda p, one=one: _plot_improvement(one, p)),
                        (f"deciles_{bus}.png", lambda p, one=one: _plot_deciles(one, p))]
    names = ["benchmark.json", "report.md", *(name for name, _ in figures)]
    with contextlib.ExitStack() as stack:
        tmp = {name: stack.enter_context(atomic_path(out / name, suffix=Path(name).suffix))
               for name in names}
        tmp["benchmark.json"].write_text(blob, encoding="utf-8")
        tmp["report.md"].write_text(text, encoding="utf-8")
        for name, draw in figures:
            fig = draw(plt)
            try:
                fig.savefig(tmp[name], dpi=90)
            finally:
                plt.close(fig)


# ----------------------------------------------------------------------------- report
def _pct(iv: dict[str, float], digits: int = 1) -> str:
    return (f"{100 * iv['value']:+.{digits}f} [{100 * iv['low']:+.{digits}f}, "
            f"{100 * iv['high']:+.{digits}f}]")


#: How the report names a bus.
BUS_NAMES = {"ideal": "the ideal bus", "as_built": "the bus as built"}


def _bus_name(bus: str) -> str:
    return BUS_NAMES.get(bus, f"the {bus} bus")


def _intro_lines(result: dict[str, Any], every: str) -> list[str]:
    s = result["settings"]
    ep = result["episodes"]
    conf = round(100 * s["confidence"])
    mach = result["machine"]
    classes = ", ".join(f"{c} {n}" for c, n in ep["road_classes"].items())
    return [
        f"{s['episodes']} episodes per controller, the same for every controller{every} (reset "
        f"seeds {s['eval_seeds'][0]}..{s['eval_seeds'][1]}, evaluation seed index "
        f"{s['seed']}): the env's defaults (real fleet truncated to the bus's range, "
        f"{ep['mass_range_kg'][0]:,.0f}-{ep['mass_range_kg'][1]:,.0f} kg drawn, mean "
        f"{ep['mean_mass_kg']:,.0f} kg; ISO 8608 roads {classes}; "
        f"{ep['speed_range_mps'][0]:.1f}-{ep['speed_range_mps'][1]:.1f} m/s; "
        f"{s['duration_s']:g} s episodes).",
        "",
        f"Change = mean(controller) / mean(passive) - 1 on the paired episodes (negative is "
        f"better), in %, with its {conf} % bootstrap interval ({s['n_resamples']:,} "
        "resamples; paired BCa over episodes; for a policy with several training runs the "
        "two-stage bootstrap over the runs, then the episodes). Stroke: mean deflection RMS / "
        "largest |d| of all episodes, in % of the stroke limit. Power: mean absolute "
        "mechanical power of the four actuators, sum_i |F_i (d_i,k+1 - d_i,k)| / dt (active "
        "only; the force is held over the step). Worst decile: the mass "
        "decile with the least W_k improvement. Cost: microseconds of `predict` per "
        "bus-step, the env's `step` per bus-step in brackets (same run; "
        f"{mach['cpu_count']} cores, load {mach['load_average_1min']:.1f}).",
        "",
    ]


def _table_lines(result: dict[str, Any], level: str, figures: tuple[str, str]) -> list[str]:
    """One bus's ranked table, per-decile tables and figures (``level``: the headings')."""
    conf = round(100 * result["settings"]["confidence"])
    lines = [
        "Inputs: what the controller observes (`*`: privileged, not measured on a bus as "
        "such: the full state includes the road under the wheels).",
        "",
        "| rank | controller | mode | inputs | W_k RMS (m/s^2) | W_k change (%) "
        "| wheel-load RMS (N) | wheel-load change (%) | stroke RMS / max (%) | power (W) "
        "| terminations | worst decile: W_k change (%) | cost (us/step) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c in result["controllers"]:
        st = c["stroke"]
        power = f"{c['energy']['actuator_power_w']:.0f}" if c["energy"] else "-"
        runs = f" ({c['training_runs']} runs)" if c["training_runs"] > 1 else ""
        ref = c["label"] == result["reference"]
        wd = c["worst_decile"]
        worst = f"D{wd['decile']}: {_pct(wd['wk_change_vs_passive'])}"
        cost = c["cost"]
        lines.append(
            f"| {c['rank']} | {c['label']}{runs} | {c['action_mode']} | {c['inputs']} | "
            f"{c['wk_accel_rms_mps2']:.4f} | "
            f"{'reference' if ref else _pct(c['wk_change_vs_passive'])} | "
            f"{c['wheel_load_rms_n']:.0f} | "
            f"{'reference' if ref else _pct(c['wheel_load_change_vs_passive'])} | "
            f"{100 * st['rms_fraction']:.1f} / {100 * st['max_fraction']:.0f} | {power} | "
            f"{c['terminations']} | "
            f"{'-' if ref else worst} | "
            f"{cost['predict_us_per_bus_step']:.1f} ({cost['env_step_us_per_bus_step']:.1f}) |")
    cached = [c["label"] for c in result["controllers"] if c["cached"]]
    if cached:
        lines += ["", "Reused from an earlier run with the same settings and code (their cost "
                  "is that run's): " + ", ".join(cached) + "."]
    d = result["deciles"]
    n_deciles = len(d["episodes"])

    def decile_table(cell: Callable[[dict[str, Any]], str]) -> list[str]:
        rows = [c for c in result["controllers"] if c["label"] != result["reference"]]
        return (["| controller | " + " | ".join(f"D{k + 1}" for k in range(n_deciles)) + " |",
                 "|---|" + "---|" * n_deciles]
                + [f"| {c['label']} | " + " | ".join(cell(x) for x in c["deciles"]) + " |"
                   for c in rows])

    lines += ["", f"{level} W_k change per mass decile (%, {conf} % interval)", "",
              "Deciles of the episodes' masses (equal episode counts): " + "; ".join(
                  f"D{k + 1} {lo:,.0f}-{hi:,.0f} kg" for k, (lo, hi)
                  in enumerate(d["mass_ranges_kg"])) + ".", ""]
    lines += decile_table(lambda x: _pct(x["wk_change_vs_passive"], 0))
    lines += ["", f"{level} Wheel-load change per mass decile (%)", ""]
    lines += decile_table(lambda x: f"{100 * x['wheel_load_change_vs_passive']['value']:+.1f}")
    lines += ["", f"![improvement per controller]({figures[0]})", "",
              f"![improvement per mass decile]({figures[1]})", ""]
    return lines


def benchmark_markdown(result: dict[str, Any]) -> str:
    """The benchmark as Markdown: settings, the ranked table, the per-decile table; with
    several buses the side-by-side table of ranks and reality gaps first, then each bus's
    tables."""
    lines = ["# Control benchmark", ""]
    if "buses" in result:
        buses = result["settings"]["realisms"]
        lines = ["# Control benchmark: " + " and ".join(_bus_name(b) for b in buses), ""]
    if result.get("command"):
        lines += [f"Regenerate: `{result['command']}`", ""]
    if "buses" not in result:
        lines += _intro_lines(result, "")
        return "\n".join(lines + _table_lines(result, "##", ("improvement.png",
                                                              "deciles.png")))
    lines += _intro_lines(result, " and every bus")
    for bus, gap in result.get("reality_gap", {}).items():
        lines += _gap_lines(result, bus, gap)
    for bus in buses:
        lines += [f"## {_bus_name(bus)[0].upper()}{_bus_name(bus)[1:]}", ""]
        lines += _table_lines(_bus_result(result, bus), "###",
                              (f"improvement_{bus}.png", f"deciles_{bus}.png"))
    return "\n".join(lines)


def _gap_lines(result: dict[str, Any], bus: str, gap: dict[str, Any]) -> list[str]:
    """The side-by-side table of the ideal bus and ``bus``, and the ideal designs on it."""
    conf = round(100 * result["settings"]["confidence"])
    name = _bus_name(bus)
    lines = [
        f"## The ideal bus and {name}, side by side", "",
        f"Rank: among the rows on both buses (passive aside), on each bus. Reality gap: the "
        f"W_k change on {name} minus the W_k change on the ideal bus, in points (positive: "
        f"worse on {name}), on the same episodes, with its {conf} % interval (paired BCa "
        "bootstrap over the episodes, drawn once for both buses; for a learned policy of "
        "several training runs the two-stage bootstrap, its runs paired where the same "
        "policy runs on both buses); the same for the wheel load. A model-based controller "
        "is designed for the bus it runs on; a learned policy `NAME` runs on "
        f"{name} as `NAME_{bus}` where that policy is shipped (column 'on {name}').", "",
        f"| controller | mode | rank: ideal | rank: {bus} | W_k change: ideal (%) "
        f"| W_k change: {bus} (%) | reality gap: W_k (points) "
        f"| reality gap: wheel load (points) | on {name} |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for g in gap["rows"]:
        runs = g["training_runs"]
        if g["kind"] == "learned":
            what = g["policy"][bus] + (f" ({runs[bus]} runs)" if runs[bus] > 1 else "")
            what += ", the same policy" if g["same_policy"] else ""
        else:
            what = f"designed for {bus}" if g["designed_for_the_bus"] else "the same controller"
        lab = g["label"] + (f" ({runs['ideal']} runs)" if runs["ideal"] > 1 else "")
        lines.append(
            f"| {lab} | {g['action_mode']} | {g['rank']['ideal']} | {g['rank'][bus]} | "
            f"{_pct(g['wk_change_vs_passive']['ideal'])} | "
            f"{_pct(g['wk_change_vs_passive'][bus])} | {_pct(g['wk_gap'])} | "
            f"{_pct(g['wheel_load_gap'])} | {what} |")
    fallback = [g["label"] for g in gap["rows"]
                if g["kind"] == "learned" and g["same_policy"]]
    if fallback:
        lines += ["", f"No policy trained for {name} is shipped for " + ", ".join(fallback)
                  + f": the ideal bus's policy runs on {name} too (its gap is the cost of "
                  "the imperfections to a policy that does not know them)."]
    if gap["ideal_design"]:
        lines += [
            "", f"### What modelling the bus buys: the ideal designs on {name}", "",
            f"Each model-based controller designed for the ideal bus, run on {name}, beside "
            f"its design for {name} (the row above). Modelling buys: the ideal design's W_k "
            f"change minus the change of the design for {name}, on {name}, in points "
            "(positive: modelling the lag, the delay, the noise and the camera is better by "
            f"that much; paired BCa, {conf} %). Gap: the ideal design on {name} against "
            "the same controller on the ideal bus.", "",
            f"| controller | W_k change: design for {bus} (%) | W_k change: ideal design (%) "
            "| modelling buys (points) | reality gap of the ideal design (points) |",
            "|---|---|---|---|---|"]
        for d in gap["ideal_design"]:
            lines.append(
                f"| {d['variant_of']} | {_pct(d['wk_change_of_the_design_for_the_bus'])} | "
                f"{_pct(d['wk_change_vs_passive'])} | {_pct(d['modelling_buys'])} | "
                f"{_pct(d['wk_gap'])} |")
    lines += ["", "![W_k change on both buses and the reality gap](reality_gap.png)", ""]
    return lines


def _plot_improvement(result: dict[str, Any], plt: Any) -> Any:
    rows = [c for c in result["controllers"] if c["label"] != result["reference"]]
    n = max(1, len(rows))
    fig, axes = plt.subplots(1, 2, figsize=(11, 1.2 + 0.32 * n), sharey=True)
    y = np.arange(len(rows))[::-1]
    conf = round(100 * result["settings"]["confidence"])
    for ax, key, title in ((axes[0], "wk_change_vs_passive", "W_k RMS improvement"),
                           (axes[1], "wheel_load_change_vs_passive",
                            "wheel-load RMS improvement")):
        v = np.array([-100 * c[key]["value"] for c in rows])
        lo = np.array([-100 * c[key]["high"] for c in rows])
        hi = np.array([-100 * c[key]["low"] for c in rows])
        colors = ["tab:orange" if c["action_mode"] == "active" else "tab:blue" for c in rows]
        ax.barh(y, v, color=colors, alpha=0.8)
        ax.errorbar(v, y, xerr=[v - lo, hi - v], fmt="none", ecolor="k", capsize=2, lw=1)
        ax.axvline(0, color="grey", lw=0.8)
        ax.set(xlabel=f"{title} over passive (%), {conf} % interval")
        ax.grid(axis="x", alpha=0.3)
    axes[0].set_yticks(y, [c["label"] for c in rows], fontsize=8)
    axes[0].set_title("blue: semi-active, orange: active", fontsize=9)
    fig.tight_layout()
    return fig


def _plot_deciles(result: dict[str, Any], plt: Any) -> Any:
    rows = [c for c in result["controllers"] if c["label"] != result["reference"]]
    ncol = 4
    nrow = max(1, -(-len(rows) // ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(12, 0.6 + 2.1 * nrow), sharex=True,
                             sharey=True, squeeze=False)
    ranges = result["deciles"]["mass_ranges_kg"]
    x = np.arange(1, len(ranges) + 1)
    for ax in axes.ravel()[len(rows):]:
        ax.set_visible(False)
    for ax, c in zip(axes.ravel(), rows, strict=False):
        for key, color in (("wk_change_vs_passive", "tab:blue"),
                           ("wheel_load_change_vs_passive", "tab:green")):
            v = np.array([-100 * d[key]["value"] for d in c["deciles"]])
            lo = np.array([-100 * d[key]["high"] for d in c["deciles"]])
            hi = np.array([-100 * d[key]["low"] for d in c["deciles"]])
            ax.fill_between(x, lo, hi, color=color, alpha=0.25, lw=0)
            ax.plot(x, v, color=color, marker="o", ms=2.5, lw=1)
        ax.axhline(0, color="grey", lw=0.8)
        ax.set_title(c["label"], fontsize=8)
        ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("mass decile (1 = lightest)", fontsize=8)
    for ax in axes[:, 0]:
        ax.set_ylabel("improvement (%)", fontsize=8)
    fig.suptitle("improvement over passive per mass decile: W_k RMS (blue), wheel-load RMS "
                 f"(green), {round(100 * result['settings']['confidence'])} % intervals",
                 fontsize=9)
    fig.tight_layout()
    return fig



def _plot_gap(result: dict[str, Any], plt: Any) -> Any:
    """W_k improvement on the ideal bus and on each other bus, and the reality gap."""
    gaps = result["reality_gap"]
    bus, gap = next(iter(gaps.items()))
    rows = gap["rows"]
    n = max(1, len(rows))
    fig, axes = plt.subplots(1, 2, figsize=(11, 1.2 + 0.36 * n), sharey=True)
    y = np.arange(len(rows))[::-1]
    conf = round(100 * result["settings"]["confidence"])

    def bars(ax: Any, ivs: list[dict[str, float]], dy: float, color: str, label: str,
             sign: float) -> None:
        v = np.array([sign * 100 * iv["value"] for iv in ivs])
        lo = np.array([100 * min(sign * iv["low"], sign * iv["high"]) for iv in ivs])
        hi = np.array([100 * max(sign * iv["low"], sign * iv["high"]) for iv in ivs])
        ax.barh(y + dy, v, height=0.38, color=color, alpha=0.8, label=label)
        ax.errorbar(v, y + dy, xerr=[v - lo, hi - v], fmt="none", ecolor="k", capsize=2,
                    lw=1)

    bars(axes[0], [g["wk_change_vs_passive"]["ideal"] for g in rows], 0.2, "tab:blue",
         "ideal bus", -1.0)
    bars(axes[0], [g["wk_change_vs_passive"][bus] for g in rows], -0.2, "tab:red",
         _bus_name(bus), -1.0)
    axes[0].set(xlabel=f"W_k RMS improvement over passive (%), {conf} % interval")
    axes[0].legend(fontsize=8, loc="lower right")
    bars(axes[1], [g["wk_gap"] for g in rows], 0.0, "tab:gray", "gap", 1.0)
    axes[1].set(xlabel=f"reality gap: W_k change on {_bus_name(bus)} minus ideal (points)")
    for ax in axes:
        ax.axvline(0, color="grey", lw=0.8)
        ax.grid(axis="x", alpha=0.3)
    axes[0].set_yticks(y, [g["label"] for g in rows], fontsize=8)
    fig.tight_layout()
    return fig
