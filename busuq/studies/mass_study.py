"""The mass-robustness study of the learned policies: where the load assumption matters.

For a recipe of :data:`busuq.recipes.RECIPES` (``semi_active``, ``active``) the policies
trained under each load assumption of :data:`busuq.recipes.MASS_VARIANTS` (``nominal``:
every training episode at 15,742 kg; ``ass1``: the assumed distribution Ass1; ``real``:
the measured fleet, truncated to the bus's range; ``estimate``: the measured fleet with the
mass estimate in the observation, the DNN estimator's 190 kg error) and the recipe's
model-based counterpart designed at the nominal mass and scheduled on the mass estimate
(``design_mass="nominal"`` / ``"estimate"``) are evaluated on the same evaluation episodes
(the benchmark's: reset seeds :func:`busuq.evaluation.eval_seeds`, the real fleet). The
study reports, overall and per mass decile (the episodes ranked by mass, ten equal groups,
as the benchmark's :func:`busuq.studies.benchmark.decile_groups`):

- each row's W_k and wheel-load change against the passive damper, with its paired BCa
  interval (:func:`busuq.intervals.paired_change_interval`);
- each variant's W_k against the ``real`` policy of its recipe (its first training run),
  ``mean(variant) / mean(real) - 1`` on the paired episodes, with its interval over the
  episodes; each variant is one training run, so the ``real`` policy's other training runs
  (``real[seed_1]``, ...) are rows too, against the same base: the effect of a training
  seed alone. A variant's difference says something about the load assumption where it
  exceeds what the training seeds give (with some 40 per-decile intervals per recipe,
  a few exclude 0 by chance);
- the model-based controller scheduled on the estimate against its nominal design.

``busuq evaluate --study mass --runs DIR --out OUT`` runs it (``DIR/<variant>/<recipe>``:
a trained policy folder each; the ``real`` policies default to the shipped ones);
``OUT/mass_study.json`` and ``OUT/mass_study.md`` are written together at the end.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from busuq.utils.validation import check_choice, check_count, check_number

__all__ = ["MODEL_BASED", "mass_study", "mass_study_markdown"]

#: The recipe's model-based counterpart: ``(controller, its options)``.
MODEL_BASED: dict[str, tuple[str, dict[str, Any]]] = {
    "semi_active": ("mpc_semi_active", {"preview": "none"}),
    "active": ("lqr", {}),
}
_METRICS = ("wk_accel_rms_mps2", "wheel_load_rms_n")


def _rows(recipe: str, runs_dir: Path | None) -> list[tuple[str, Any]]:
    """``(label, policy)`` rows of a recipe: the variants' policy folders, then the
    model-based controller at ``design_mass`` nominal and estimate."""
    from busuq.evaluation import policy_runs, shipped_policies
    from busuq.recipes import MASS_VARIANTS

    rows: list[tuple[str, Any]] = []
    for v in MASS_VARIANTS:
        path = None if runs_dir is None else runs_dir / v / recipe
        if path is not None and path.exists():
            found = policy_runs(path)
        elif v == "real":
            shipped = shipped_policies()
            if recipe not in shipped:
                raise FileNotFoundError(f"no {runs_dir}/real/{recipe} and no shipped policy "
                                        f"{recipe!r}")
            found = policy_runs(shipped[recipe])
        else:
            raise FileNotFoundError(f"no trained policy {path} (train it with busuq train "
                                    f"--recipe {recipe} --mass-variant {v} --out {path})")
        rows.append((v, found[0]))
        if v == "real":  # its other training runs: the yardstick of a training seed's effect
            rows += [(f"real[{r.name}]", r) for r in found[1:]]
    name, opts = MODEL_BASED[recipe]
    for dm in ("nominal", "estimate"):
        rows.append((f"{name}[{dm}]", (name, {**opts, "design_mass": dm})))
    return rows


def _evaluate(policy: Any, seeds: list[int], batch_size: int,
              overrides: dict[str, Any]) -> dict[str, Any]:
    from busuq.evaluation import evaluate_policy, resolve_policy

    if isinstance(policy, tuple):
        pol, kw = resolve_policy(policy[0], **policy[1])
    else:
        pol, kw = resolve_policy(str(policy))
    res = evaluate_policy(pol, seeds=seeds, env_kwargs={**kw, **overrides},
                          batch_size=batch_size)
    return {"per_episode": {m: res["per_episode"][m] for m in _METRICS},
            "mass_kg": res["mass_kg"], "terminated": int(np.sum(res["terminated"]))}


def _iv(x: NDArray, ref: NDArray, rng: np.random.Generator, n: int) -> dict[str, float]:
    from busuq.intervals import paired_change_interval

    return {k: 100.0 * v for k, v in
            paired_change_interval(x, ref, rng=rng, n_resamples=n).to_dict().items()}


def mass_study(out_dir: str | Path, *, runs_dir: str | Path | None = None,
               recipes: Sequence[str] = ("semi_active", "active"), episodes: int = 512,
               seed: int = 1, duration_s: float | None = None, batch_size: int = 256,
               n_resamples: int = 10_000, bootstrap_seed: int = 0,
               log: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Run the study (module docstring) and write ``mass_study.json`` / ``.md``.

    Args:
        out_dir: output folder.
        runs_dir: folder with ``<variant>/<recipe>`` policy folders (a run, or a folder of
            training runs whose first is taken); ``real`` defaults to the shipped policy.
        recipes: recipes of :data:`MODEL_BASED`.
        episodes: evaluation episodes (>= 20: two per decile), the same for every row.
        seed: evaluation seed index.
        duration_s: episode duration, s (default: the env's 10 s).
        batch_size: buses per vector env.
        n_resamples: bootstrap resamples per interval.
        bootstrap_seed: seed of the intervals' generator.
        log: callback for messages.

    Returns:
        The contents of ``mass_study.json``.
    """
    from busuq.evaluation import eval_seeds
    from busuq.studies.benchmark import decile_groups
    from busuq.utils.atomic import atomic_open

    for r in recipes:
        check_choice("recipe", r, tuple(MODEL_BASED))
    check_count("episodes", episodes, 20)
    check_count("batch_size", batch_size, 1, 100_000)
    check_count("n_resamples", n_resamples, 100)
    over: dict[str, Any] = {}
    if duration_s is not None:
        over["episode_duration_s"] = check_number("duration_s", duration_s, "s", 0.0, 600.0,
                                                  lo_open=True)
    say = log or (lambda _m: None)
    runs = None if runs_dir is None else Path(runs_dir)
    rows_of = {recipe: _rows(recipe, runs) for recipe in recipes}  # every policy found first
    seeds = eval_seeds(seed, episodes)
    t0 = time.perf_counter()
    say("passive")
    ref = _evaluate("passive", seeds, batch_size, over)
    groups = decile_groups(ref["mass_kg"])
    edges = [[float(ref["mass_kg"][g].min()), float(ref["mass_kg"][g].max())] for g in groups]
    rng = np.random.default_rng(bootstrap_seed)
    result: dict[str, Any] = {"episodes": episodes, "seed": seed,
                              "episode_duration_s": duration_s, "reset_seeds":
                              [seeds[0], seeds[-1]], "decile_mass_kg": edges,
                              "n_resamples": n_resamples, "recipes": {}}
    for recipe in recipes:
        rows = rows_of[recipe]
        evaluated = {}
        for label, pol in rows:
            say(f"{recipe}: {label}")
            ev = _evaluate(pol, seeds, batch_size, over)
            if not np.array_equal(ev["mass_kg"], ref["mass_kg"]):
                raise RuntimeError(f"{recipe}/{label}: not the reference's episodes")
            evaluated[label] = (pol, ev)
        out_rows = {}
        wk_ref = ref["per_episode"]["wk_accel_rms_mps2"]
        load_ref = ref["per_episode"]["wheel_load_rms_n"]
        real = evaluated["real"][1]["per_episode"]["wk_accel_rms_mps2"]
        name = MODEL_BASED[recipe][0]
        nominal = evaluated[f"{name}[nominal]"][1]["per_episode"]["wk_accel_rms_mps2"]
        for label, (pol, ev) in evaluated.items():
            wk = ev["per_episode"]["wk_accel_rms_mps2"]
            load = ev["per_episode"]["wheel_load_rms_n"]
            row = {"policy": str(pol) if not isinstance(pol, tuple) else
                   {"controller": pol[0], "options": pol[1]},
                   "terminated": ev["terminated"],
                   "wk_change": _iv(wk, wk_ref, rng, n_resamples),
                   "wheel_load_change": _iv(load, load_ref, rng, n_resamples),
                   "wk_change_deciles": [_iv(wk[g], wk_ref[g], rng, n_resamples)
                                         for g in groups]}
            base = None
            if label in ("nominal", "ass1", "estimate") or label.startswith("real["):
                base = real
            elif label == f"{name}[estimate]":
                base = nominal
            if base is not None:
                row["wk_vs_base"] = _iv(wk, base, rng, n_resamples)
                row["wk_vs_base_deciles"] = [_iv(wk[g], base[g], rng, n_resamples)
                                             for g in groups]
            out_rows[label] = row
        result["recipes"][recipe] = out_rows
    result["wall_s"] = round(time.perf_counter() - t0, 1)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    md = mass_study_markdown(result)
    with atomic_open(out / "mass_study.json") as fh:
        json.dump(result, fh, indent=1)
    with atomic_open(out / "mass_study.md") as fh:
        fh.write(md)
    return result


def _f(iv: dict[str, float], d: int = 1) -> str:
    return f"{iv['value']:+.{d}f} [{iv['low']:+.{d}f}, {iv['high']:+.{d}f}]"


def mass_study_markdown(result: dict[str, Any]) -> str:
    """The study's tables (Markdown)."""
    lines = ["# Mass-robustness study of the learned policies", "",
             f"{result['episodes']} evaluation episodes (reset seeds "
             f"{result['reset_seeds'][0]}..{result['reset_seeds'][1]}), the same for every "
             "row; changes in %, 95 % paired BCa intervals "
             f"({result['n_resamples']} resamples). Deciles of the episodes' masses: "
             + "; ".join(f"D{i + 1} {lo:,.0f}-{hi:,.0f} kg"
                         for i, (lo, hi) in enumerate(result["decile_mass_kg"])) + ".", ""]
    for recipe, rows in result["recipes"].items():
        lines += [f"## {recipe}", "",
                  "| row | W_k vs passive | wheel load vs passive | W_k vs base | "
                  "worst decile (W_k vs passive) | terminations |",
                  "|---|---|---|---|---|---|"]
        for label, r in rows.items():
            dec = r["wk_change_deciles"]
            k = int(np.argmax([d["value"] for d in dec]))
            vs = _f(r["wk_vs_base"]) if "wk_vs_base" in r else "-"
            lines.append(f"| {label} | {_f(r['wk_change'])} | {_f(r['wheel_load_change'])} | "
                         f"{vs} | D{k + 1}: {_f(dec[k])} | {r['terminated']} |")
        lines += ["", "W_k vs passive per decile:", "",
                  "| row | " + " | ".join(f"D{i + 1}" for i in range(10)) + " |",
                  "|---|" + "---|" * 10]
        for label, r in rows.items():
            lines.append(f"| {label} | " + " | ".join(f"{d['value']:+.1f}"
                                                      for d in r["wk_change_deciles"]) + " |")
        lines += ["", "W_k vs base (the `real` policy; the nominal design) per decile, with "
                  "intervals:", "",
                  "| row | " + " | ".join(f"D{i + 1}" for i in range(10)) + " |",
                  "|---|" + "---|" * 10]
        for label, r in rows.items():
            if "wk_vs_base_deciles" in r:
                lines.append(f"| {label} | " + " | ".join(
                    _f(d, 0) for d in r["wk_vs_base_deciles"]) + " |")
        lines.append("")
    return "\n".join(lines)
