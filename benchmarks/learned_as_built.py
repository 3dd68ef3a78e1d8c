"""The learned policies on the ideal bus and on the bus as built: the goals of issue 24.

Every row runs on the control benchmark's episodes (``--seed 1 --episodes 512``: the
reset seeds of :func:`busuq.evaluation.eval_seeds`, the same masses, roads and speeds for
every row and bus), against the passive damper on the same episodes and bus, with the
benchmark's intervals (a learned row pools its three training runs: the two-stage
bootstrap over runs, then episodes; a controller's row the paired BCa bootstrap):

- the classical counterparts on the bus as built: ``sh_add`` and the ``lqg`` designed for
  it (``design_realism`` None: the bus it runs on; the robust design mass), and on the
  ideal bus;
- each learned policy NAME (today's four) on the ideal bus and on the bus as built, and
  ``NAME_as_built`` on both; the *reality gap* ``NAME on the ideal bus -> NAME_as_built
  on the bus as built`` in points of W_k change, with a two-stage bootstrap interval of
  the difference (the same resampled episodes for both rows);
- per mass decile (the episodes ranked by mass): the worst decile's W_k change and its
  gap to the row's mean.

A preview policy keeps its own camera window on the other bus: today's 6 m look-ahead on
the bus as built is ``preview_range_m=(0, 6)`` with the as-built noise and latency, and an
as-built policy's 4.5-15 m window on the ideal bus is that window without noise or
latency. Each row's per-episode values are cached in ``OUT/runs`` (a rerun with the same
episodes, runs and env reuses them; delete the folder after retraining a policy).

    .venv/bin/python benchmarks/learned_as_built.py --out DIR [--episodes 512] [--seed 1]
        [--rows ROW,ROW] [--json]

Writes ``DIR/learned_as_built.json`` and ``DIR/learned_as_built.md``.
"""

from __future__ import annotations

import argparse
import json
import time
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from busuq.evaluation import eval_seeds, evaluate_policy, policy_runs, resolve_policy
from busuq.intervals import hierarchical_change_interval, paired_change_interval
from busuq.utils.atomic import write_json, write_text

LEARNED = ("semi_active", "semi_active_preview", "active", "active_preview")
#: Each bus's env keywords.
BUSES = {"ideal": {"realism": "ideal"}, "as_built": {"realism": "as_built"}}
#: The goals: name -> (reality gap at most, points; the counterpart row, margin points).
GOALS = {"semi_active": (3.0, "sh_add", 3.0), "semi_active_preview": (7.0, "sh_add", 8.0),
         "active": (3.0, "lqg", 0.0), "active_preview": (3.0, "lqg", 15.0)}
DECILE_GAP_GOAL = 3.0


def _bus_kwargs(policy_kw: dict[str, Any], bus: str) -> dict[str, Any]:
    """The env keywords of a policy on a bus (a preview keeps its own camera window)."""
    kw = {**policy_kw, **BUSES[bus]}
    if kw.get("preview") == "lookahead":
        own = policy_kw.get("realism", "ideal")
        if own == "ideal" and bus == "as_built":
            kw["preview_range_m"] = (0.0, float(policy_kw.get("preview_distance_m", 6.0)))
            kw.pop("preview_distance_m", None)
        elif own == "as_built" and bus == "ideal":
            kw["preview_range_m"] = (4.5, 15.0)
    return kw


def _evaluate(label: str, sources: list[Any], env_kw: dict[str, Any], seeds: list[int],
              cache: Path, log: Any) -> dict[str, Any]:
    path = cache / f"{label}.npz"
    key = json.dumps({"sources": [str(x) for x in sources], "env": env_kw}, sort_keys=True,
                     default=str)
    if path.is_file():
        z = np.load(path)
        if list(z["seeds"]) == seeds and "key" in z.files and str(z["key"]) == key:
            return {"wk": z["wk"], "load": z["load"], "mass": z["mass"],
                    "terminated": z["terminated"], "wall_s": float(z["wall_s"])}
    t0 = time.perf_counter()
    wk, load, term = [], [], []
    mass = None
    for src in sources:
        r = evaluate_policy(src, seeds=seeds, env_kwargs=env_kw, batch_size=256)
        wk.append(r["per_episode"]["wk_accel_rms_mps2"])
        load.append(r["per_episode"]["wheel_load_rms_n"])
        term.append(r["terminated"])
        if mass is not None and not np.array_equal(mass, r["mass_kg"]):
            raise RuntimeError(f"{label}: the runs' episodes differ")
        mass = r["mass_kg"]
    out = {"wk": np.array(wk), "load": np.array(load), "mass": mass,
           "terminated": np.array(term), "wall_s": time.perf_counter() - t0}
    cache.mkdir(parents=True, exist_ok=True)
    np.savez(path, seeds=np.array(seeds), key=np.array(key), **out)
    log(f"{label}: {out['wall_s']:.0f} s")
    return out


def _change(x: np.ndarray, ref: np.ndarray, rng: int) -> dict[str, float]:
    if x.shape[0] == 1:
        iv = paired_change_interval(x[0], ref, rng=rng, n_resamples=4000)
    else:
        iv = hierarchical_change_interval(x, ref, rng=rng, n_resamples=4000)
    return {k: 100.0 * v for k, v in iv.to_dict().items()}


def _gap(a: dict[str, Any], ref_a: np.ndarray, b: dict[str, Any], ref_b: np.ndarray,
         rng: int, n: int = 4000) -> dict[str, float]:
    """Points of W_k change ``b - a`` (both rows on the same episodes), two-stage bootstrap."""
    g = np.random.default_rng(rng)
    xa, xb = a["wk"], b["wk"]
    ne = ref_a.shape[0]
    boot = np.empty(n)
    for i in range(n):
        idx = g.integers(0, ne, ne)
        ra, rb = g.integers(0, xa.shape[0], xa.shape[0]), g.integers(0, xb.shape[0],
                                                                      xb.shape[0])
        boot[i] = (xb[rb][:, idx].mean() / ref_b[idx].mean()
                   - xa[ra][:, idx].mean() / ref_a[idx].mean())
    value = xb.mean() / ref_b.mean() - xa.mean() / ref_a.mean()
    lo, hi = np.quantile(boot, [0.025, 0.975])
    return {"value": 100.0 * value, "low": 100.0 * lo, "high": 100.0 * hi}


def _deciles(x: np.ndarray, ref: np.ndarray, mass: np.ndarray) -> dict[str, Any]:
    rank = np.argsort(np.argsort(mass, kind="stable"), kind="stable")
    dec = rank * 10 // mass.size
    per = [100.0 * (x[:, dec == k].mean() / ref[dec == k].mean() - 1.0) for k in range(10)]
    k = int(np.argmax(per))
    mean = 100.0 * (x.mean() / ref.mean() - 1.0)
    return {"per_decile": per, "worst": f"D{k + 1}", "worst_wk_change_pct": per[k],
            "gap_to_mean_points": per[k] - mean}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--episodes", type=int, default=512)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--rows", default=None, help="only these rows (comma list of labels)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    out = Path(args.out)
    seeds = eval_seeds(args.seed, args.episodes)
    log = (lambda m: None) if args.json else (lambda m: print(m, flush=True))
    only = set(args.rows.split(",")) if args.rows else None
    t0 = time.perf_counter()
    rows: dict[str, dict[str, Any]] = {}
    refs: dict[tuple[str, str], np.ndarray] = {}

    def passive(mode: str, bus: str) -> np.ndarray:
        if (mode, bus) not in refs:
            r = _evaluate(f"passive[{mode},{bus}]", ["passive"],
                          {"action_mode": mode, **BUSES[bus]}, seeds, out / "runs", log)
            refs[(mode, bus)] = r["wk"][0]
            refs[(mode, bus, "load")] = r["load"][0]  # type: ignore[index]
        return refs[(mode, bus)]

    def row(label: str, sources: list[Any], env_kw: dict[str, Any], bus: str) -> None:
        if only is not None and label not in only:
            return
        mode = env_kw.get("action_mode", "semi_active")
        ref = passive(mode, bus)
        r = _evaluate(label, sources, env_kw, seeds, out / "runs", log)
        rng = zlib.crc32(label.encode())
        rows[label] = {"bus": bus, "mode": mode, "runs": len(sources), **r,
                       "wk_change_pct": _change(r["wk"], ref, rng),
                       "wheel_load_change_pct": _change(
                           r["load"], refs[(mode, bus, "load")], rng),  # type: ignore[index]
                       "deciles": _deciles(r["wk"], ref, r["mass"]),
                       "terminations": int(r["terminated"].sum())}

    for bus in BUSES:
        for name in ("sh_add", "lqg"):
            pol, kw = resolve_policy(name)
            row(f"{name}[{bus}]", [pol], {**kw, **BUSES[bus]}, bus)
    for name in LEARNED:
        for variant in (name, f"{name}_as_built"):
            try:
                pol, kw = resolve_policy(variant)
            except FileNotFoundError:
                continue
            from busuq.evaluation import shipped_policies

            runs = policy_runs(shipped_policies()[variant])
            for bus in BUSES:
                row(f"{variant}[{bus}]", [str(r) for r in runs], _bus_kwargs(kw, bus), bus)
    # the goals
    goals = {}
    for name, (gap_max, counterpart, margin) in GOALS.items():
        ideal, built = rows.get(f"{name}[ideal]"), rows.get(f"{name}_as_built[as_built]")
        base = rows.get(f"{counterpart}[as_built]")
        if ideal is None or built is None or base is None:
            continue
        mode = built["mode"]
        gap = _gap(ideal, passive(ideal["mode"], "ideal"), built, passive(mode, "as_built"),
                   rng=7)
        lead = base["wk_change_pct"]["value"] - built["wk_change_pct"]["value"]
        g = {"reality_gap_points": gap, "reality_gap_goal": gap_max,
             "reality_gap_met": gap["value"] <= gap_max,
             "counterpart": f"{counterpart}[as_built]", "lead_points": lead,
             "lead_goal": margin, "lead_met": lead >= margin,
             "worst_decile_gap": built["deciles"]["gap_to_mean_points"],
             "worst_decile_met": built["deciles"]["gap_to_mean_points"] <= DECILE_GAP_GOAL}
        if name == "semi_active":
            g["wheel_load_points"] = built["wheel_load_change_pct"]["value"]
            g["counterpart_wheel_load_points"] = base["wheel_load_change_pct"]["value"]
            g["wheel_load_met"] = g["wheel_load_points"] <= g["counterpart_wheel_load_points"]
        goals[name] = g
    result = {"episodes": args.episodes, "seed": args.seed,
              "eval_seeds": [seeds[0], seeds[-1]], "wall_s": time.perf_counter() - t0,
              "rows": {k: {kk: vv for kk, vv in v.items()
                           if kk not in ("wk", "load", "mass", "terminated")}
                       for k, v in rows.items()},
              "goals": goals}
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "learned_as_built.json", json.loads(json.dumps(result, default=float)))
    write_text(out / "learned_as_built.md", _markdown(result))
    if args.json:
        print(json.dumps(result, default=float))
    else:
        print(_markdown(result))


def _pct(d: dict[str, float]) -> str:
    return f"{d['value']:+.1f} [{d['low']:+.1f}, {d['high']:+.1f}]"


def _markdown(res: dict[str, Any]) -> str:
    lines = [f"# Learned policies on the ideal bus and the bus as built ({res['episodes']} "
             f"paired episodes, eval seeds {res['eval_seeds'][0]}..{res['eval_seeds'][1]})",
             "", "| row | bus | runs | W_k change (%) | wheel-load change (%) | worst decile "
             "(gap to mean) | terminations |", "|---|---|---|---|---|---|---|"]
    for label, r in res["rows"].items():
        d = r["deciles"]
        lines.append(f"| `{label}` | {r['bus']} | {r['runs']} | {_pct(r['wk_change_pct'])} | "
                     f"{_pct(r['wheel_load_change_pct'])} | {d['worst']}: "
                     f"{d['worst_wk_change_pct']:+.1f} ({d['gap_to_mean_points']:.1f}) | "
                     f"{r['terminations']} |")
    lines += ["", "| policy | reality gap (points) | goal | lead over counterpart (points) "
              "| goal | worst decile gap | wheel load |", "|---|---|---|---|---|---|---|"]
    for name, g in res["goals"].items():
        wl = (f"{g['wheel_load_points']:+.1f} vs {g['counterpart_wheel_load_points']:+.1f} "
              f"({'met' if g['wheel_load_met'] else 'missed'})" if "wheel_load_met" in g
              else "")
        lines.append(
            f"| `{name}_as_built` | {_pct(g['reality_gap_points'])} | <= "
            f"{g['reality_gap_goal']:g}: {'met' if g['reality_gap_met'] else 'missed'} | "
            f"{g['lead_points']:+.1f} over `{g['counterpart']}` | >= {g['lead_goal']:g}: "
            f"{'met' if g['lead_met'] else 'missed'} | {g['worst_decile_gap']:.1f} "
            f"({'met' if g['worst_decile_met'] else 'missed'}) | {wl} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
