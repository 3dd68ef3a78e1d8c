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

``busuq evaluate --study mass --runs DIR --out OUT [--recipes semi_active]`` runs it
(``DIR/<variant>/<recipe>``: a trained policy folder each; the ``real`` policies default to
the shipped ones). A row is what its run's own ``config.json`` says it is: each run's
training record must name the row's recipe and mass variant (``training.recipe``,
``training.mass_variant``, as ``busuq train --recipe R --mass-variant V`` writes them), so a
run in the wrong folder is refused, not reported under the folder's name.
``OUT/mass_study.json``, ``OUT/mass_study.md`` and ``OUT/deciles.png`` (W_k change against
passive per mass decile, every row, with its intervals: the benchmark's figure) are
written together at the end.
"""

from __future__ import annotations

import json
import time
import zlib
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from busuq.utils.textio import read_json
from busuq.utils.validation import check_choice, check_count, check_number

__all__ = ["MASS_STUDY_FILES", "MODEL_BASED", "check_run", "mass_study",
           "mass_study_markdown"]

#: The study's output files, written together.
MASS_STUDY_FILES = ("mass_study.json", "mass_study.md", "deciles.png")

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
        for run in found:
            check_run(run, recipe, v)
        rows.append((v, found[0]))
        if v == "real":  # its other training runs: the yardstick of a training seed's effect
            rows += [(f"real[{r.name}]", r) for r in found[1:]]
    name, opts = MODEL_BASED[recipe]
    for dm in ("nominal", "estimate"):
        rows.append((f"{name}[{dm}]", (name, {**opts, "design_mass": dm})))
    return rows


def check_run(run: Path, recipe: str, variant: str) -> None:
    """A run is the row it stands in: its config's training record names ``recipe`` and
    ``variant`` (ValueError naming the file and the fields otherwise)."""
    cfg_path = Path(run) / "config.json"
    config = read_json(cfg_path)
    training = config.get("training") if isinstance(config, dict) else None
    if (not isinstance(training, dict) or "recipe" not in training
            or "mass_variant" not in training):
        raise ValueError(f"{cfg_path}: no training record naming its recipe and mass variant "
                         f"(training.recipe, training.mass_variant); the study reads them "
                         f"from each run: train it with busuq train --recipe {recipe} "
                         f"--mass-variant {variant}")
    if training["recipe"] != recipe or training["mass_variant"] != variant:
        raise ValueError(f"{cfg_path}: a run of recipe {training['recipe']!r} trained with "
                         f"mass_variant={training['mass_variant']!r}, in the folder of "
                         f"the {variant!r} row of recipe {recipe!r}; move it to "
                         f"{training['mass_variant']}/{training['recipe']} or train the "
                         f"row's run")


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
        recipes: recipes of :data:`MODEL_BASED` (one or both).
        episodes: evaluation episodes (>= 20: two per decile), the same for every row.
        seed: evaluation seed index.
        duration_s: episode duration, s (default: the env's 10 s).
        batch_size: buses per vector env.
        n_resamples: bootstrap resamples per interval.
        bootstrap_seed: seed of the intervals' generator.
        log: callback for messages.

    Returns:
        The contents of ``mass_study.json``.

    Raises:
        FileNotFoundError: a variant's run is missing.
        ValueError: a bad argument, or a run whose config names another recipe or mass
            variant than its row (:func:`check_run`), before anything is evaluated.
    """
    from busuq.evaluation import eval_seeds
    from busuq.studies.benchmark import decile_groups

    if not recipes:
        raise ValueError(f"recipes=() is empty; give one or more of {list(MODEL_BASED)}")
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
    def row_rng(recipe: str, label: str) -> np.random.Generator:
        # one stream per row (as the benchmark's): a row's intervals do not depend on the
        # rows before it
        return np.random.default_rng([bootstrap_seed,
                                      zlib.crc32(f"{recipe}/{label}".encode())])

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
            rng = row_rng(recipe, label)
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
    _write_outputs(Path(out_dir), result)
    return result


def _write_outputs(out: Path, result: dict[str, Any]) -> None:
    """:data:`MASS_STUDY_FILES`, all of them or none (:func:`busuq.utils.atomic.write_files`)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from busuq.utils.atomic import nan_to_none, write_files

    blob = json.dumps(nan_to_none(result), indent=1, allow_nan=False)
    md = mass_study_markdown(result)

    def figure(path: Path) -> None:
        fig = plot_deciles(result, plt)
        try:
            fig.savefig(path, dpi=90)
        finally:
            plt.close(fig)

    write_files(out, {"mass_study.json": lambda p: p.write_text(blob, encoding="utf-8"),
                      "mass_study.md": lambda p: p.write_text(md, encoding="utf-8"),
                      "deciles.png": figure})


def plot_deciles(result: dict[str, Any], plt: Any) -> Any:
    """The W_k change against passive per mass decile of every row, one panel per recipe,
    with the rows' paired intervals (the benchmark's ``deciles.png`` for this study)."""
    recipes = list(result["recipes"])
    fig, axes = plt.subplots(1, len(recipes), figsize=(6.5 * len(recipes), 4.2),
                             squeeze=False, sharey=True)
    x = np.arange(1, len(result["decile_mass_kg"]) + 1)
    for ax, recipe in zip(axes[0], recipes, strict=True):
        for label, r in result["recipes"][recipe].items():
            dec = r["wk_change_deciles"]
            v = np.array([d["value"] for d in dec])
            lo = np.array([d["low"] for d in dec])
            hi = np.array([d["high"] for d in dec])
            line, = ax.plot(x, v, marker="o", ms=2.5, lw=1.2, label=label)
            ax.fill_between(x, lo, hi, color=line.get_color(), alpha=0.15, lw=0)
        ax.axhline(0, color="grey", lw=0.8)
        ax.set(title=recipe, xlabel="mass decile (1 = lightest)", xticks=x)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[0][0].set_ylabel("W_k RMS change vs passive (%)")
    fig.suptitle(f"mass study: W_k change per mass decile, {result['episodes']} paired "
                 "episodes, 95 % intervals", fontsize=9)
    fig.tight_layout()
    return fig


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
