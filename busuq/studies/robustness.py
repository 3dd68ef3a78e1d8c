"""The mass-robustness study: controllers per mass decile and per mass distribution.

:func:`robustness_study` evaluates every policy (:func:`busuq.evaluation.evaluate_policy`,
each loaded once) at stratified masses in each decile of the real distribution (the same
roads for all policies) and over the Ass1, Ass2 and Real distributions, and writes
``robustness.json``, ``robustness.md`` (tables), ``deciles.png`` and ``distributions.png``.
``busuq evaluate --study robustness --out DIR`` runs it.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from busuq.evaluation import EVAL_SEED_BASE, evaluate_policy, improvement, resolve_policy, summarize
from busuq.utils.atomic import atomic_path, nan_to_none, write_text
from busuq.utils.validation import check_count

__all__ = ["DEFAULT_STUDY_POLICIES", "decile_masses", "robustness_study", "study_markdown"]


def _atomic_savefig(fig: Any, path: Path) -> None:
    with atomic_path(path, suffix=path.suffix) as tmp:
        fig.savefig(tmp, dpi=120)


def decile_masses(dist: Any, per_decile: int, rng: np.random.Generator) -> NDArray:
    """``(10, per_decile)`` masses, stratified: row k uniform in probability on decile k."""
    u = (np.arange(10)[:, None] + rng.random((10, per_decile))) / 10.0
    return np.asarray(dist.ppf(u.ravel()), float).reshape(10, per_decile)


#: The study's default rows (``ppo_semi_active``: the PPO policy trained on Real, beside the
#: one trained on Ass1; ``default``: the learned semi-active policy).
DEFAULT_STUDY_POLICIES = ("passive", "skyhook", "groundhook", "hybrid", "sh_add",
                          "ppo_semi_active", "default")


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

    check_count("per_decile", per_decile)
    check_count("episodes_per_dist", episodes_per_dist)
    check_count("seed", seed, 0)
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
    loaded = {p: resolve_policy(p) for p in pols}  # (policy, env keywords), loaded once
    from busuq.envs.mass_range import physical_mass_range
    from busuq.uq import restrict

    # the deciles of the distribution the env draws from: real on the bus's physical range
    real, _ = restrict(load_distribution("real"),
                       *physical_mass_range(over.get("mass_range_kg"), over.get("params")))
    rng = np.random.default_rng(seed)
    masses = decile_masses(real, per_decile, rng)
    seeds = [EVAL_SEED_BASE + 500_000 + 1000 * seed + j for j in range(masses.size)]
    dec: dict[str, dict[str, NDArray]] = {}
    for p in pols:
        say(f"deciles: {label[p]}")
        policy, kw = loaded[p]
        r = evaluate_policy(policy, seeds=seeds, mass_kg=masses.ravel(),
                            env_kwargs={**kw, **over})
        dec[p] = {m: v.reshape(10, per_decile) for m, v in r["per_episode"].items()}
    dists: dict[str, dict[str, dict[str, float]]] = {}
    per_ep: dict[str, dict[str, dict[str, NDArray]]] = {}
    for dname in ("ass1", "ass2", "real"):
        dists[dname], per_ep[dname] = {}, {}
        for p in pols:
            say(f"{dname}: {label[p]}")
            policy, kw = loaded[p]
            r = evaluate_policy(policy, episodes=episodes_per_dist, seed=seed + 1,
                                env_kwargs={**kw, **over, "mass_dist": dname})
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
    write_text(out / "robustness.json", json.dumps(nan_to_none(result), indent=2,
                                                   allow_nan=False))
    write_text(out / "robustness.md", study_markdown(result))
    return result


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
