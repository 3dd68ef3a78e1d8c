"""Evaluate suspension controllers on BusAirSuspension-v0.

:func:`evaluate_policy` runs ``episodes`` full episodes (in one native vector env, one bus
per episode) on **evaluation roads**: episode ``j`` is reset with seed
``EVAL_SEED_BASE + 1000 seed + j``, a range no training run uses (training seeds are below
``2**31``; every road is drawn from the env's seeded generator, so disjoint seeds give
disjoint roads). Each controller sees exactly the same masses and roads for the same
``seed`` (paired comparison).

Metrics per episode (then averaged):

- ``wk_accel_rms_mps2``: ISO 2631-1 W_k weighted RMS of the CG vertical acceleration;
- ``wheel_load_rms_n``: RMS over time and the four wheels of the dynamic wheel load;
- ``deflection_rms_m``: RMS over time and corners of the suspension deflection;
- ``return``: the sum of rewards.

and, per episode only (:data:`EXTRA_METRICS`, for the benchmark :mod:`busuq.studies.benchmark`):

- ``deflection_max_m``: the largest ``|d|`` over time and corners;
- ``actuator_power_w``: mean absolute mechanical power of the four actuators (``active``
  mode; 0 in ``semi_active`` mode, where the dampers only dissipate). The force
  ``F_i = a_i F_max`` is held over the control step, so its work over step ``k`` is
  exactly ``F_i,k (d_i,k+1 - d_i,k)`` with ``d`` the deflection (extension positive, the
  direction of ``F``): ``P = sum_k sum_i |F_i,k (d_i,k+1 - d_i,k)| / T``, W;
- ``actuator_force_rms_n``: RMS over time and corners of ``F`` (``active``; else 0).

The metrics come from what ``step`` returns and its ``info`` (``wk_accel_mps2``,
``wheel_load_n``, ``deflection_m``; the env's Info table) and the actions, nothing inside
the env, as Stable-Baselines3's ``evaluate_policy`` does. A policy given by name is loaded
once (:func:`resolve_policy`). The mass-robustness study is :mod:`busuq.studies.robustness`, the
control benchmark :mod:`busuq.studies.benchmark`.
"""

from __future__ import annotations

import contextlib
import functools
import inspect
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from busuq.learned import one_torch_thread
from busuq.utils.validation import check_choice, check_count, check_number

__all__ = ["CONTROLLER_OPTIONS", "DESIGN_MASSES", "DESIGN_REALISMS", "EVAL_SEED_BASE",
           "EXTRA_METRICS", "METRICS",
           "PREVIEW_MODES", "check_options", "controller_options", "eval_seeds",
           "evaluate_policy", "improvement", "load_policy", "load_policy_run",
           "one_blas_thread", "policy_path", "policy_runs", "record_policy_episodes",
           "resolve_policy", "shipped_policies", "summarize", "training_status"]

#: First evaluation seed; every training reset seed is below ``2**31``
#: (:data:`busuq.training.TRAIN_SEED_LIMIT`).
EVAL_SEED_BASE = 2**31 + 7_000_000
#: Metric names of :func:`evaluate_policy` (means: :func:`summarize`).
METRICS = ("wk_accel_rms_mps2", "wheel_load_rms_n", "deflection_rms_m", "return")
#: Further per-episode values of :func:`evaluate_policy` (not in :func:`summarize`).
EXTRA_METRICS = ("deflection_max_m", "actuator_power_w", "actuator_force_rms_n")
#: The default policy's folder in ``busuq.assets``: the learned semi-active policy without
#: preview (:mod:`busuq.learned`; ``ppo_semi_active`` is the earlier PPO policy).
DEFAULT_POLICY = ("policies", "semi_active")
#: Road preview modes of the env (``preview``).
PREVIEW_MODES = ("none", "lookahead", "wheelbase")
#: Design-mass choices of the model-based controllers (``design_mass``;
#: :data:`busuq.controllers.scheduling.DESIGN_MASSES`, which a test checks this is: this
#: module does not import the controllers until it needs them).
DESIGN_MASSES = ("robust", "nominal", "true", "estimate")
#: What the model-based controllers' designs know of the bus (``design_realism``;
#: :data:`busuq.controllers.realism.DESIGN_REALISMS`, likewise).
DESIGN_REALISMS = ("ideal", "as_built")
#: Controller options (:meth:`busuq.controllers.Controller.env_requirements`): name ->
#: ``check(field, value)``, which returns the value or raises ValueError naming the field,
#: the value, its unit and the allowed range.
CONTROLLER_OPTIONS: dict[str, Callable[[str, Any], Any]] = {
    "preview": lambda field, v: check_choice(field, v, PREVIEW_MODES),
    "preview_distance_m": lambda field, v: check_number(field, v, "m", 0.0, 50.0,
                                                        lo_open=True),
    "preview_points": lambda field, v: check_count(field, v, 1, 100),
    "design_mass": lambda field, v: check_choice(field, v, DESIGN_MASSES),
    "design_realism": lambda field, v: check_choice(field, v, DESIGN_REALISMS),
}


def check_options(options: dict[str, Any], names: dict[str, str] | None = None) -> dict:
    """Validate controller options (:data:`CONTROLLER_OPTIONS`); ``names`` renames the
    fields in messages (e.g. ``{"preview": "--preview"}``)."""
    out = {}
    for key, value in options.items():
        if key not in CONTROLLER_OPTIONS:
            raise ValueError(f"unknown controller option {key!r}; allowed: "
                             f"{sorted(CONTROLLER_OPTIONS)}")
        out[key] = CONTROLLER_OPTIONS[key]((names or {}).get(key, key), value)
    return out


def controller_options(cls: type) -> dict[str, Any]:
    """The options of :data:`CONTROLLER_OPTIONS` a controller class takes, with defaults.

    Read from the parameters of ``cls.__init__`` (``inspect.Parameter.empty`` for an
    option without a default); a class whose ``__init__`` takes ``**kwargs`` is probed
    through :meth:`~busuq.controllers.Controller.env_requirements` instead (an option is
    taken if the probe does not raise).
    """
    params = inspect.signature(cls.__init__).parameters
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
        probes = {"preview": "lookahead", "preview_distance_m": 6.0, "preview_points": 10,
                  "design_mass": "nominal", "design_realism": "ideal"}
        out = {}
        for key, value in probes.items():
            kw = {key: value} if key in ("preview", "design_mass", "design_realism") else {
                "preview": "lookahead", key: value}
            try:
                cls.env_requirements(**kw)
            except ValueError:
                continue
            out[key] = inspect.Parameter.empty
        return out
    return {k: params[k].default for k in CONTROLLER_OPTIONS if k in params}


def shipped_policies() -> dict[str, Path]:
    """The trained policies in ``busuq.assets/policies`` by name.

    Every folder holding a policy (a learned policy, ``config.json`` + ``policy.pt``; an SB3
    one, ``config.json`` + ``model.zip``; or sub-folders of training runs holding them,
    :func:`policy_runs`) is named by its folder name; ``"default"`` names the folder of
    :data:`DEFAULT_POLICY` as well.
    """
    from busuq.assets import ROOT

    root = ROOT / "policies"
    out: dict[str, Path] = {}
    if not root.is_dir():
        return out
    for d in sorted(p for p in root.iterdir() if p.is_dir()):
        try:
            policy_runs(d)
        except FileNotFoundError:
            continue
        out[d.name] = d
    if DEFAULT_POLICY[-1] in out:
        out["default"] = out[DEFAULT_POLICY[-1]]
    return out


def policy_path(name: str, shipped: dict[str, Path] | None = None) -> Path | None:
    """The saved policy ``name`` names: a shipped policy's folder (``shipped``, default
    :func:`shipped_policies`) or an existing path; ``None`` if it is neither."""
    shipped = shipped_policies() if shipped is None else shipped
    if name in shipped:
        return shipped[name]
    path = Path(name)
    return path if path.exists() else None


def _is_run(p: Path) -> bool:
    """A saved policy run: an SB3 ``.zip``, or a folder with ``model.zip`` (SB3) or
    ``policy.pt`` + ``config.json`` (learned).

    Raises:
        ValueError: ``p`` is another file (a learned policy's ``policy.pt`` or
            ``config.json``: its folder is the policy).
    """
    from busuq.learned import is_learned_policy

    if p.is_file():
        if p.suffix == ".zip":
            return True
        if is_learned_policy(p.parent) and p.name in ("policy.pt", "config.json"):
            raise ValueError(f"{p}: a file of the learned policy in {p.parent}; give the "
                             f"folder (config.json + policy.pt), --policy {p.parent}")
        raise ValueError(f"{p}: not a saved policy; expected a folder with config.json and "
                         f"policy.pt (learned) or model.zip (SB3), or an SB3 .zip")
    return (p / "model.zip").is_file() or is_learned_policy(p)


def policy_runs(path: str | Path) -> list[Path]:
    """The training runs of a saved policy: ``[path]`` for one run (an SB3 ``.zip`` or a
    folder with ``model.zip``, or a learned policy's folder with ``policy.pt``), else its
    sub-folders holding one (one per training seed, sorted by name).

    Raises:
        FileNotFoundError: neither.
    """
    p = Path(path)
    if _is_run(p):
        return [p]
    runs = sorted(d for d in p.iterdir() if d.is_dir() and _is_run(d)) if p.is_dir() else []
    if not runs:
        raise FileNotFoundError(f"no policy at {p} (model.zip or policy.pt) nor in its "
                                "sub-folders")
    return runs


def load_policy_run(path: str | Path, *, allow_incomplete: bool = False) -> Any:
    """One saved run: a :class:`~busuq.learned.LearnedPolicy` or an
    :class:`~busuq.controllers.SB3Policy` (``allow_incomplete``: also a run whose training
    did not finish)."""
    from busuq.controllers import SB3Policy
    from busuq.learned import is_learned_policy, load_learned_policy

    p = Path(path)
    if is_learned_policy(p):
        return load_learned_policy(p, allow_incomplete=allow_incomplete)
    return SB3Policy.load(p, allow_incomplete=allow_incomplete)


def training_status(policy: Any) -> dict[str, Any] | None:
    """``None`` for a finished training run (or a controller); for a run whose training did
    not finish, how far it got: ``{"iterations_done", "iterations"}`` (learned) or
    ``{"timesteps_done", "timesteps_requested"}`` (SB3)."""
    config = getattr(policy, "config", None)
    if not isinstance(config, dict):
        return None
    training = config.get("training", config)
    if not isinstance(training, dict) or training.get("complete") is not False:
        return None
    keys = (("iterations_done", "iterations") if "iterations_done" in training else
            ("timesteps_done", "timesteps_requested"))
    return {k: training.get(k) for k in keys}


def resolve_policy(name: str, *, allow_incomplete: bool = False,
                   **options: Any) -> tuple[Any, dict[str, Any]]:
    """A policy by name and the env keywords it needs, loading a saved policy once.

    Args:
        name: a controller of :data:`busuq.controllers.CONTROLLERS` (``passive``,
            ``skyhook``, ``sh_add``, ``lqr``, ...), a shipped policy
            (:func:`shipped_policies`: ``"default"``, ``"semi_active"``, ...) or the path of
            a trained policy; a policy of several training runs (sub-folders
            ``seed_0``, ``seed_1``, ...) is its first run here (the benchmark evaluates them
            all).
        allow_incomplete: load a trained policy whose training did not finish (stopped by
            ``max_wall_s`` or an interrupt; :func:`training_status` says how far it got).
        **options: the controller's options (:data:`CONTROLLER_OPTIONS`: ``preview``,
            ``preview_distance_m``, ``preview_points``, ``design_mass``,
            ``design_realism``), validated here
            and passed to ``env_requirements`` and to the controller; a controller that
            does not take one raises ValueError, a trained policy takes none.

    Returns:
        ``(policy, env_kwargs)``: for a controller a factory ``env -> controller`` (its
        class, or the class with the options bound) and the env keywords it needs
        (:meth:`~busuq.controllers.Controller.env_requirements`); for a
        trained policy the loaded :class:`~busuq.learned.LearnedPolicy` or
        :class:`~busuq.controllers.SB3Policy` and its training env's keywords without the
        mass distribution and the reward weights (evaluation uses the real distribution
        and the env's default weights, so returns compare across policies; what the
        policy's inputs and outputs depend on is kept).

    Raises:
        FileNotFoundError: ``name`` is neither a controller, a shipped policy, nor a path.
        ValueError: a bad option value, or an option the policy does not take.
    """
    from busuq.controllers import CONTROLLERS

    options = check_options(options)
    if name in CONTROLLERS:
        cls = CONTROLLERS[name]
        try:
            kw = cls.env_requirements(**options)
        except ValueError as exc:
            raise ValueError(f"policy={name!r}: {exc}") from None
        return (functools.partial(cls, **options) if options else cls), kw
    shipped = shipped_policies()
    p = policy_path(name, shipped)
    if p is None:
        raise FileNotFoundError(f"policy={name!r} is neither a controller "
                                f"{sorted(CONTROLLERS)}, a shipped policy "
                                f"{sorted(shipped)}, nor an existing path")
    if options:
        raise ValueError(f"policy={name!r} is a trained policy and takes no options "
                         f"{sorted(options)} (its env settings are its training config's)")
    runs = policy_runs(p)
    pol = load_policy_run(runs[0], allow_incomplete=allow_incomplete)
    kw = pol.env_kwargs
    for key in ("mass_dist", *_REWARD_KEYS):
        kw.pop(key, None)
    return pol, {k: tuple(v) if isinstance(v, list) else v for k, v in kw.items()}


_REWARD_KEYS = ("comfort_weight", "road_holding_weight", "travel_weight", "energy_weight",
                "termination_penalty")


def load_policy(name: str, env: Any, **options: Any) -> Any:
    """A policy by name (:func:`resolve_policy`), a controller built for ``env``."""
    policy, _ = resolve_policy(name, **options)
    return policy if hasattr(policy, "predict") else policy(env)


def eval_seeds(seed: int, episodes: int) -> list[int]:
    """Reset seeds of the evaluation episodes: ``EVAL_SEED_BASE + 1000 seed + j``."""
    check_count("seed", seed, 0)
    check_count("episodes", episodes)
    return [EVAL_SEED_BASE + 1000 * int(seed) + j for j in range(episodes)]


@contextlib.contextmanager
def one_blas_thread() -> Iterator[None]:
    """Every BLAS call of the block on one thread (``threadpoolctl``), restored afterwards.

    A controller's design (Riccati and Lyapunov solutions, matrix exponentials) gives other
    bits on two BLAS threads than on one; Dask starts its workers with one
    (``OMP_NUM_THREADS=1`` and the like). The studies that run on Dask evaluate each unit
    inside this block, serially too, so that a unit's numbers do not depend on where it ran.
    """
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        yield


def evaluate_policy(policy: Any | str, *, episodes: int = 32, seed: int = 0,
                    mass_kg: float | Sequence[float] | None = None,
                    env_kwargs: dict[str, Any] | None = None, batch_size: int = 64,
                    seeds: Sequence[int] | None = None,
                    progress: Callable[[float], None] | None = None) -> dict[str, Any]:
    """Run ``episodes`` evaluation episodes of a controller and return per-episode metrics.

    Args:
        policy: a controller with SB3's ``predict(obs, state, episode_start,
            deterministic)``, a callable ``env -> controller`` (e.g. a controller class),
            or a name for :func:`resolve_policy` (loaded once).
        episodes: number of episodes (>= 1).
        seed: evaluation seed index (episodes get seeds ``EVAL_SEED_BASE + 1000 seed + j``).
        mass_kg: fix the mass (scalar, or one per episode) instead of drawing it.
        env_kwargs: env keyword arguments (e.g. ``mass_dist``, ``action_mode``).
        batch_size: buses per native vector env call.
        seeds: explicit reset seeds (overrides ``seed``).
        progress: called after every step with the episodes' progress made by it
            (``buses / horizon``; the calls of a run add up to ``episodes``).

    ``predict`` gets ``episode_start`` (``(n,)`` bool, true on the first step of an
    episode), so a controller with a state (an observer, a warm start) can reset it; each
    batch starts new episodes.

    Returns:
        ``{"episodes", "per_episode": {metric: (episodes,)}, "mass_kg", "road_class",
        "speed_mps", "terminated", "seeds", "timing"}``; ``per_episode`` holds
        :data:`METRICS` and :data:`EXTRA_METRICS`; ``timing`` the seconds spent in the
        controller's ``predict`` and in the env's ``step``, and the bus-steps they made
        (``{"predict_s", "step_s", "bus_steps"}``).
    """
    from busuq.envs.vector_env import BusAirSuspensionVectorEnv

    check_count("episodes", episodes)
    check_count("batch_size", batch_size)
    if seeds is None:
        seeds = eval_seeds(check_count("seed", seed, 0), episodes)
    seeds = list(seeds)
    if not seeds:
        raise ValueError("seeds=[] is empty; give at least one reset seed")
    if isinstance(policy, str):
        policy, _ = resolve_policy(policy)
    episodes = len(seeds)
    masses = None
    if mass_kg is not None:
        masses = np.broadcast_to(np.asarray(mass_kg, float), (episodes,))
    kw = dict(env_kwargs or {})
    out = {m: np.zeros(episodes) for m in (*METRICS, *EXTRA_METRICS)}
    info_mass = np.zeros(episodes)
    info_speed = np.zeros(episodes)
    info_class: list[str] = [""] * episodes
    terminated_any = np.zeros(episodes, dtype=bool)
    timing = {"predict_s": 0.0, "step_s": 0.0, "bus_steps": 0}
    venv = None
    ctrl = None
    clock = time.perf_counter
    with one_torch_thread():  # the env steps its buses on every core
        for start in range(0, episodes, batch_size):
            rows = slice(start, min(episodes, start + batch_size))
            n = rows.stop - rows.start
            if venv is None or venv.num_envs != n:
                venv = BusAirSuspensionVectorEnv(n, **kw)
                ctrl = _resolve(policy, venv)
            active = venv.settings.action_mode == "active"
            fmax = venv.settings.max_active_force_n
            horizon = venv.settings.horizon
            options = None if masses is None else {"mass_kg": masses[rows]}
            obs, info = venv.reset(seed=list(seeds[rows]), options=options)
            # the episodes' draws (after the last step a terminated bus has been reset)
            info_mass[rows] = info["mass_kg"]
            info_speed[rows] = info["speed_mps"]
            info_class[rows] = list(info["road_class"])
            alive = np.ones(n, dtype=bool)
            first = np.ones(n, dtype=bool)
            ended = np.zeros(n, dtype=bool)
            acc = {k: np.zeros(n) for k in ("wk2", "load2", "defl2", "ret", "steps",
                                            "work", "force2")}
            dmax = np.zeros(n)
            defl = info["deflection_m"]
            k = 0
            while alive.any():  # every episode ends (truncation at the env's horizon)
                t0 = clock()
                act, _ = ctrl.predict(obs, episode_start=first, deterministic=True)
                t1 = clock()
                act = np.asarray(act, np.float32)
                obs, rew, term, trunc, info = venv.step(act)
                timing["predict_s"] += t1 - t0
                timing["step_s"] += clock() - t1
                timing["bus_steps"] += n
                k += 1
                a = alive.astype(float)
                acc["wk2"] += a * info["wk_accel_mps2"]**2
                acc["load2"] += a * (info["wheel_load_n"]**2).mean(axis=1)
                acc["defl2"] += a * (info["deflection_m"]**2).mean(axis=1)
                dmax = np.where(alive, np.maximum(dmax, np.abs(info["deflection_m"]).max(1)),
                                dmax)
                if active:
                    force = fmax * act.astype(float)
                    acc["work"] += a * np.abs(force * (info["deflection_m"] - defl)).sum(1)
                    acc["force2"] += a * (force**2).mean(axis=1)
                defl = info["deflection_m"]
                acc["ret"] += a * rew
                acc["steps"] += a
                terminated_any[rows] |= alive & term
                alive &= ~(term | trunc)
                # a bus that ended is reset by the next step (its action there is ignored),
                # which returns the first observation of its next episode
                first, ended = ended, term | trunc
                if progress is not None and k <= horizon:
                    progress(n / horizon)
            if progress is not None and k < horizon:
                progress(n * (horizon - k) / horizon)
            steps = acc["steps"]
            dur = steps * venv.dt
            out["wk_accel_rms_mps2"][rows] = np.sqrt(acc["wk2"] / steps)
            out["wheel_load_rms_n"][rows] = np.sqrt(acc["load2"] / steps)
            out["deflection_rms_m"][rows] = np.sqrt(acc["defl2"] / steps)
            out["return"][rows] = acc["ret"]
            out["deflection_max_m"][rows] = dmax
            out["actuator_power_w"][rows] = acc["work"] / dur
            out["actuator_force_rms_n"][rows] = np.sqrt(acc["force2"] / steps)
    return {"episodes": episodes, "per_episode": out, "mass_kg": info_mass,
            "speed_mps": info_speed, "road_class": info_class, "terminated": terminated_any,
            "seeds": seeds, "timing": timing}


def _resolve(policy: Any, venv: Any) -> Any:
    """The controller of ``policy`` for ``venv`` (names: :func:`load_policy`)."""
    if isinstance(policy, str):
        return load_policy(policy, venv)
    if isinstance(policy, type):  # a controller class: build it for this env
        return policy(venv)
    if hasattr(policy, "predict"):
        return policy
    if callable(policy):
        return policy(venv)
    raise ValueError(f"policy={policy!r} has no predict(obs) and is not a name or factory")


def record_policy_episodes(policy: Any | str, path: str | Path, *, seeds: Sequence[int],
                           mass_kg: float | None = None,
                           env_kwargs: dict[str, Any] | None = None,
                           label: str = "") -> Path:
    """Replay evaluation episodes of a controller in a single env and record them to rerun.

    The single env gives the same trajectories as the vector env :func:`evaluate_policy`
    uses (tested step by step), so the recorded episodes are the evaluated ones with the
    same ``seeds``. Written atomically; nothing is left behind on error.

    Args:
        policy: as for :func:`evaluate_policy`.
        path: the ``.rrd`` file.
        seeds: reset seeds of the episodes to record (e.g. the first evaluation seeds).
        mass_kg: fix the mass (as in :func:`evaluate_policy`).
        env_kwargs: env keyword arguments.
        label: text added to the episode labels (e.g. the policy name).
    """
    from busuq.envs.bus_env import BusAirSuspensionEnv
    from busuq.envs.recording import RecordEpisodes

    if len(seeds) < 1:
        raise ValueError("seeds=[] is empty; record at least 1 episode")
    env = RecordEpisodes(BusAirSuspensionEnv(**dict(env_kwargs or {})), path, label=label)
    ok = False
    try:
        ctrl = _resolve(policy, env)
        options = None if mass_kg is None else {"mass_kg": float(mass_kg)}
        with one_torch_thread():  # a small network: one thread is many times faster
            for s in seeds:
                obs, _ = env.reset(seed=int(s), options=options)
                done = False
                first = np.ones(1, dtype=bool)
                while not done:
                    act, _ = ctrl.predict(obs, episode_start=first, deterministic=True)
                    obs, _, term, trunc, _ = env.step(np.asarray(act, np.float32))
                    done = bool(term or trunc)
                    first = np.zeros(1, dtype=bool)
        ok = True
    finally:
        if ok:
            env.close()
        else:
            env.discard()
    return Path(path)


def summarize(result: dict[str, Any]) -> dict[str, float]:
    """Mean of each metric of :data:`METRICS` over the episodes."""
    return {m: float(np.mean(result["per_episode"][m])) for m in METRICS}


def improvement(policy: NDArray, passive: NDArray) -> float:
    """Relative improvement of a paired metric: ``1 - mean(policy) / mean(passive)``."""
    return float(1.0 - np.mean(policy) / np.mean(passive))
