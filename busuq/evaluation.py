"""Evaluate suspension controllers on BusAirSuspension-v0, and the mass-robustness study.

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

:func:`robustness_study` compares policies per mass decile of the real distribution and
over the Ass1 / Ass2 / Real distributions, writes plots and a Markdown table.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from busuq.atomic import atomic_open, atomic_path

__all__ = ["EVAL_SEED_BASE", "METRICS", "evaluate_policy", "load_policy", "robustness_study",
           "summarize"]

#: First evaluation seed (training runs use seeds < 2**31).
EVAL_SEED_BASE = 2**31 + 7_000_000
#: Metric names of :func:`evaluate_policy`.
METRICS = ("wk_accel_rms_mps2", "wheel_load_rms_n", "deflection_rms_m", "return")
#: The shipped policy's folder in ``busuq.assets``.
DEFAULT_POLICY = ("policies", "ppo_semi_active")


def load_policy(name: str, env: Any) -> Any:
    """A controller by name: a baseline, ``"default"`` (the shipped policy) or a path."""
    from busuq.controllers import BASELINES, SB3Policy, make_controller

    if name in BASELINES:
        return make_controller(name, env)
    if name == "default":
        from busuq.assets import path as asset_path

        return SB3Policy.load(asset_path(*DEFAULT_POLICY))
    p = Path(name)
    if not p.exists():
        raise FileNotFoundError(f"policy={name!r} is neither a baseline "
                                f"{sorted(BASELINES)}, 'default', nor an existing path")
    return SB3Policy.load(p)


def _eval_seeds(seed: int, episodes: int) -> list[int]:
    return [EVAL_SEED_BASE + 1000 * int(seed) + j for j in range(episodes)]


def evaluate_policy(policy: Any | str, *, episodes: int = 32, seed: int = 0,
                    mass_kg: float | Sequence[float] | None = None,
                    env_kwargs: dict[str, Any] | None = None, batch_size: int = 64,
                    seeds: Sequence[int] | None = None) -> dict[str, Any]:
    """Run ``episodes`` evaluation episodes of a controller and return per-episode metrics.

    Args:
        policy: a controller with ``predict(obs, deterministic=True)`` (or a name for
            :func:`load_policy`), or a callable ``env -> controller``.
        episodes: number of episodes (>= 1).
        seed: evaluation seed index (episodes get seeds ``EVAL_SEED_BASE + 1000 seed + j``).
        mass_kg: fix the mass (scalar, or one per episode) instead of drawing it.
        env_kwargs: env keyword arguments (e.g. ``mass_dist``, ``action_mode``).
        batch_size: buses per native vector env call.
        seeds: explicit reset seeds (overrides ``seed``).

    Returns:
        ``{"episodes", "per_episode": {metric: (episodes,)}, "mass_kg", "road_class",
        "speed_mps", "terminated"}``.
    """
    from busuq.envs.vector_env import BusAirSuspensionVectorEnv

    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes={episodes!r} must be an integer >= 1")
    seeds = list(seeds) if seeds is not None else _eval_seeds(seed, episodes)
    episodes = len(seeds)
    masses = None
    if mass_kg is not None:
        masses = np.broadcast_to(np.asarray(mass_kg, float), (episodes,))
    kw = dict(env_kwargs or {})
    out = {m: np.zeros(episodes) for m in METRICS}
    info_mass = np.zeros(episodes)
    info_speed = np.zeros(episodes)
    info_class: list[str] = [""] * episodes
    terminated_any = np.zeros(episodes, dtype=bool)
    venv = None
    ctrl = None
    for start in range(0, episodes, batch_size):
        rows = slice(start, min(episodes, start + batch_size))
        n = rows.stop - rows.start
        if venv is None or venv.num_envs != n:
            venv = BusAirSuspensionVectorEnv(n, **kw)
            ctrl = _resolve(policy, venv)
        options = None if masses is None else {"mass_kg": masses[rows]}
        obs, info = venv.reset(seed=list(seeds[rows]), options=options)
        horizon = venv.core.horizon
        alive = np.ones(n, dtype=bool)
        wk2 = np.zeros(n)
        load2 = np.zeros(n)
        defl2 = np.zeros(n)
        ret = np.zeros(n)
        steps = np.zeros(n)
        for _ in range(horizon):
            act, _ = ctrl.predict(obs, deterministic=True)
            obs, rew, term, trunc, info = venv.step(np.asarray(act, np.float32))
            core = venv.core
            a = alive.astype(float)
            wk2 += a * core.wk_accel**2
            load2 += a * (core.wheel_load_n**2).mean(axis=1)
            defl2 += a * (core.deflection_m**2).mean(axis=1)
            ret += a * rew
            steps += a
            terminated_any[rows] |= alive & term
            alive &= ~(term | trunc)
            if not alive.any():
                break
        out["wk_accel_rms_mps2"][rows] = np.sqrt(wk2 / steps)
        out["wheel_load_rms_n"][rows] = np.sqrt(load2 / steps)
        out["deflection_rms_m"][rows] = np.sqrt(defl2 / steps)
        out["return"][rows] = ret
        info_mass[rows] = info["mass_kg"] if masses is None else masses[rows]
        info_speed[rows] = info["speed_mps"]
        info_class[rows] = list(info["road_class"])
        # the info after the last step is the next episode's (NextStep autoreset happens on
        # the next call, so it still describes these episodes)
    return {"episodes": episodes, "per_episode": out, "mass_kg": info_mass,
            "speed_mps": info_speed, "road_class": info_class, "terminated": terminated_any,
            "seeds": seeds}


def _resolve(policy: Any, venv: Any) -> Any:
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
        raise ValueError("record_policy_episodes: no seeds given (record at least 1 episode)")
    env = RecordEpisodes(BusAirSuspensionEnv(**dict(env_kwargs or {})), path, label=label)
    ok = False
    try:
        ctrl = _resolve(policy, env)
        options = None if mass_kg is None else {"mass_kg": float(mass_kg)}
        for s in seeds:
            obs, _ = env.reset(seed=int(s), options=options)
            done = False
            while not done:
                act, _ = ctrl.predict(obs, deterministic=True)
                obs, _, term, trunc, _ = env.step(np.asarray(act, np.float32))
                done = bool(term or trunc)
        ok = True
    finally:
        if ok:
            env.close()
        else:
            env.discard()
    return Path(path)


def summarize(result: dict[str, Any]) -> dict[str, float]:
    """Mean of each metric over the episodes."""
    return {m: float(np.mean(v)) for m, v in result["per_episode"].items()}


def improvement(policy: NDArray, passive: NDArray) -> float:
    """Relative improvement of a paired metric: ``1 - mean(policy) / mean(passive)``."""
    return float(1.0 - np.mean(policy) / np.mean(passive))


# --------------------------------------------------------------------------- study
def _atomic_write_text(path: Path, text: str) -> None:
    with atomic_open(path) as fh:
        fh.write(text)


def _atomic_savefig(fig: Any, path: Path) -> None:
    with atomic_path(path, suffix=path.suffix) as tmp:
        fig.savefig(tmp, dpi=120)


def decile_masses(dist: Any, per_decile: int, rng: np.random.Generator) -> NDArray:
    """``(10, per_decile)`` masses, stratified: row k uniform in probability on decile k."""
    u = (np.arange(10)[:, None] + rng.random((10, per_decile))) / 10.0
    return np.asarray(dist.ppf(u.ravel()), float).reshape(10, per_decile)


DEFAULT_STUDY_POLICIES = ("passive", "skyhook", "groundhook", "hybrid", "sh_add", "default")


def robustness_study(out_dir: str | Path, *, policies: Sequence[str] | None = None,
                     per_decile: int = 8, episodes_per_dist: int = 48, seed: int = 0,
                     ass1_policy: str | None = None,
                     env_overrides: dict[str, Any] | None = None,
                     progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Compare controllers over the real distribution's mass deciles and Ass1/Ass2/Real.

    The deciles are those of ``real`` truncated to the env's mass range (the bus's physical
    range unless ``env_overrides`` set ``mass_range_kg``), the distribution the env draws.

    Args:
        out_dir: folder for ``robustness.json``, ``robustness.md``, ``deciles.png``,
            ``distributions.png``.
        policies: controller names (baselines, ``default``, paths); default
            :data:`DEFAULT_STUDY_POLICIES` plus the shipped Ass1-trained policy.
        per_decile: episodes per mass decile (stratified masses, same roads for all).
        episodes_per_dist: episodes per mass distribution (Ass1, Ass2, Real).
        seed: evaluation seed index.
        ass1_policy: a policy trained on Ass1 (path), evaluated next to the default (does
            assuming Ass1 cost performance on Real?). ``None`` with default ``policies``:
            the shipped ``policies/ppo_semi_active_ass1`` if present.
        env_overrides: env keywords for every evaluation (e.g. ``episode_duration_s``).
        progress: callback for progress messages.

    Returns:
        The study's numbers (also written as JSON).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from busuq.uq import load_distribution

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    say = progress or (lambda _m: None)
    pols = list(DEFAULT_STUDY_POLICIES if policies is None else policies)
    over = dict(env_overrides or {})
    if ass1_policy is None and policies is None:
        from busuq.assets import path as asset_path

        try:
            cand = asset_path("policies", "ppo_semi_active_ass1")
            if Path(cand).exists():
                ass1_policy = str(cand)
        except FileNotFoundError:
            ass1_policy = None
    if ass1_policy is not None and ass1_policy not in pols:
        pols.append(ass1_policy)
    label = {p: ("trained on Ass1" if p == ass1_policy else p) for p in pols}
    from busuq.envs.mass_range import physical_mass_range, restrict_mass

    # the deciles of the distribution the env draws from: real on the bus's physical range
    real, _ = restrict_mass(load_distribution("real"),
                            physical_mass_range(over.get("mass_range_kg"), over.get("params")))
    rng = np.random.default_rng(seed)
    masses = decile_masses(real, per_decile, rng)
    seeds = [EVAL_SEED_BASE + 500_000 + 1000 * seed + j for j in range(masses.size)]
    dec: dict[str, dict[str, NDArray]] = {}
    for p in pols:
        say(f"deciles: {label[p]}")
        r = evaluate_policy(p, seeds=seeds, mass_kg=masses.ravel(),
                            env_kwargs={**_env_kwargs_of(p), **over})
        dec[p] = {m: v.reshape(10, per_decile) for m, v in r["per_episode"].items()}
    dists: dict[str, dict[str, dict[str, float]]] = {}
    per_ep: dict[str, dict[str, dict[str, NDArray]]] = {}
    for dname in ("ass1", "ass2", "real"):
        dists[dname], per_ep[dname] = {}, {}
        for p in pols:
            say(f"{dname}: {label[p]}")
            kw = {**_env_kwargs_of(p), **over, "mass_dist": dname}
            r = evaluate_policy(p, episodes=episodes_per_dist, seed=seed + 1, env_kwargs=kw)
            per_ep[dname][p] = r["per_episode"]
            dists[dname][p] = summarize(r)
    base = "passive" if "passive" in pols else pols[0]
    edges = np.asarray(real.ppf(np.linspace(0, 1, 11)[1:-1]), float)
    result: dict[str, Any] = {"policies": [label[p] for p in pols], "per_decile": per_decile,
                              "episodes_per_dist": episodes_per_dist, "seed": seed,
                              "env_overrides": over,
                              "decile_edges_kg": edges.tolist(), "deciles": {},
                              "distributions": {}}
    for p in pols:
        d = dec[p]
        imp = [improvement(d["wk_accel_rms_mps2"][k], dec[base]["wk_accel_rms_mps2"][k])
               for k in range(10)]
        wl = [-improvement(d["wheel_load_rms_n"][k], dec[base]["wheel_load_rms_n"][k])
              for k in range(10)]
        result["deciles"][label[p]] = {
            "wk_accel_rms_mps2": d["wk_accel_rms_mps2"].mean(axis=1).tolist(),
            "wheel_load_rms_n": d["wheel_load_rms_n"].mean(axis=1).tolist(),
            "wk_improvement_vs_passive": imp,
            "wheel_load_change_vs_passive": wl,
            "mean_mass_kg": masses.mean(axis=1).tolist(),
        }
    for dname in dists:
        result["distributions"][dname] = {}
        for p in pols:
            e = per_ep[dname][p]
            b = per_ep[dname][base]
            result["distributions"][dname][label[p]] = {
                **dists[dname][p],
                "wk_improvement_vs_passive": improvement(e["wk_accel_rms_mps2"],
                                                         b["wk_accel_rms_mps2"]),
                "wheel_load_change_vs_passive": -improvement(e["wheel_load_rms_n"],
                                                             b["wheel_load_rms_n"]),
            }
    # plots
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    x = np.arange(1, 11)
    for p in pols:
        r = result["deciles"][label[p]]
        ax[0].plot(x, r["wk_accel_rms_mps2"], marker="o", label=label[p])
        ax[1].plot(x, np.array(r["wk_improvement_vs_passive"]) * 100, marker="o",
                   label=label[p])
    ax[0].set(xlabel="mass decile of the real distribution", ylabel="W_k RMS (m/s^2)",
              title="comfort per mass decile")
    ax[1].set(xlabel="mass decile of the real distribution",
              ylabel="W_k improvement over passive (%)", title="improvement per decile")
    ax[1].axhline(10, color="grey", ls=":", lw=1)
    ax[1].axhline(20, color="grey", ls="--", lw=1)
    ax[0].legend(fontsize=8)
    fig.tight_layout()
    _atomic_savefig(fig, out / "deciles.png")
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(7, 4))
    w = 0.8 / len(pols)
    for i, p in enumerate(pols):
        vals = [result["distributions"][dn][label[p]]["wk_accel_rms_mps2"]
                for dn in ("ass1", "ass2", "real")]
        ax.bar(np.arange(3) + i * w, vals, w, label=label[p])
    ax.set_xticks(np.arange(3) + 0.4 - w / 2, ["Ass1", "Ass2", "Real"])
    ax.set(ylabel="W_k RMS (m/s^2)", title="comfort by mass distribution")
    ax.legend(fontsize=8)
    fig.tight_layout()
    _atomic_savefig(fig, out / "distributions.png")
    plt.close(fig)
    _atomic_write_text(out / "robustness.json", json.dumps(result, indent=2))
    _atomic_write_text(out / "robustness.md", study_markdown(result))
    return result


def _env_kwargs_of(p: str) -> dict[str, Any]:
    from busuq.controllers import BASELINES

    if p in BASELINES:
        return {"observe_full_state": True, "action_mode": "active"} if p == "lqr" else {}
    pol = load_policy(p, None)
    kw = pol.env_kwargs
    # evaluate on the real distribution and with the env's default reward weights (so
    # returns compare across policies); keep what the policy's inputs/outputs depend on
    for key in ("mass_dist", *_REWARD_KEYS):
        kw.pop(key, None)
    return _sanitize_env_kwargs(kw)


_REWARD_KEYS = ("comfort_weight", "road_holding_weight", "travel_weight", "energy_weight",
                "termination_penalty")


def _sanitize_env_kwargs(kw: dict[str, Any]) -> dict[str, Any]:
    out = {}
    for k, v in kw.items():
        out[k] = tuple(v) if isinstance(v, list) else v
    return out


def study_markdown(result: dict[str, Any]) -> str:
    """The study as Markdown tables."""
    lines = ["# Mass-robustness study", "",
             f"Episodes: {result['per_decile']} per mass decile of the real distribution "
             f"(stratified masses, the same evaluation roads for every policy), "
             f"{result['episodes_per_dist']} per distribution; evaluation seed "
             f"{result['seed']}. Improvement = 1 - mean(policy) / mean(passive) on paired "
             "episodes; wheel-load change = mean(policy) / mean(passive) - 1.", "",
             "## W_k RMS improvement over passive per mass decile (%)", ""]
    edges = result["decile_edges_kg"]
    hdr = "| policy | " + " | ".join(f"D{k + 1}" for k in range(10)) + " | worst |"
    lines += [hdr, "|" + "---|" * 12]
    for p, r in result["deciles"].items():
        imp = np.array(r["wk_improvement_vs_passive"]) * 100
        lines.append(f"| {p} | " + " | ".join(f"{v:.1f}" for v in imp)
                     + f" | {imp.min():.1f} |")
    lines += ["", "Decile edges (kg): " + ", ".join(f"{e:,.0f}" for e in edges), "",
              "## By mass distribution", "",
              "| distribution | policy | W_k RMS (m/s^2) | improvement (%) | wheel-load RMS (N) "
              "| wheel-load change (%) | deflection RMS (mm) |", "|---|---|---|---|---|---|---|"]
    for dn, per in result["distributions"].items():
        for p, r in per.items():
            lines.append(f"| {dn} | {p} | {r['wk_accel_rms_mps2']:.4f} | "
                         f"{100 * r['wk_improvement_vs_passive']:.1f} | "
                         f"{r['wheel_load_rms_n']:.0f} | "
                         f"{100 * r['wheel_load_change_vs_passive']:+.1f} | "
                         f"{1000 * r['deflection_rms_m']:.2f} |")
    lines += ["", "![per decile](deciles.png)", "", "![per distribution](distributions.png)",
              ""]
    return "\n".join(lines)
