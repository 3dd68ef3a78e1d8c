"""Reports of ``busuq design``: figures (matplotlib, Agg), ``report.md``, ``design.json``, a preset.

Each report function takes the result object of its operation
(:class:`~busuq.design.optimize.DesignResult`, :class:`~busuq.design.compare.CompareResult`,
:class:`~busuq.design.pareto.ParetoResult`, :class:`~busuq.design.verify.VerifyResult`) and
returns ``{file name: writer}``; :func:`busuq.utils.atomic.write_files` writes them into a staging
folder and moves them into place only when every file is complete, so a failure leaves the
output folder as it was. Constraint names, margins and their order come from the problem's
constraint table.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from busuq.design.evaluation import Evaluation, surrogate_on_measure
from busuq.design.problem import Problem
from busuq.envs.airspring import static_state
from busuq.envs.params import BusParams, to_toml

if TYPE_CHECKING:
    from busuq.design.compare import CompareResult
    from busuq.design.optimize import DesignResult
    from busuq.design.pareto import ParetoResult
    from busuq.design.verify import VerifyResult

__all__ = ["compare_report", "json_writer", "pareto_report", "run_report"]

def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _savefig(fig: Any) -> Callable[[Path], None]:
    def write(path: Path) -> None:
        plt = _plt()
        try:
            fig.savefig(path, dpi=110, format="png")
        finally:
            plt.close(fig)

    return write


def _text(content: str) -> Callable[[Path], None]:
    def write(path: Path) -> None:
        path.write_text(content, encoding="utf-8")

    return write


def json_writer(obj: Any) -> Callable[[Path], None]:
    """A writer of ``obj`` as indented JSON (no NaN)."""
    return _text(json.dumps(obj, indent=2, allow_nan=False) + "\n")


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        if v == 0.0:
            return "0"
        if not math.isfinite(v):
            return str(v)
        a = abs(v)
        return f"{v:.4g}" if 1e-3 <= a < 1e5 else f"{v:.4e}"
    return str(v)


def _table(header: list[str], rows: list[list[Any]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(_fmt(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


# --------------------------------------------------------------------------- figures
def fig_comfort_pdf(problem: Problem, evals: Mapping[str, Evaluation]) -> Any:
    """Distribution of the W_k RMS comfort over the fleet for each evaluated design.

    The continuous part of the mass distribution gives a density (a weighted kernel
    estimate of the surrogate's values, its area the probability of that part); an atom of
    the mass distribution (the empty bus) is one comfort value with its probability, drawn
    as a stem labelled with the probability, not smeared into the density.
    """
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    atom = problem.measure_atoms
    stems = []
    for label, e in evals.items():
        y, w = surrogate_on_measure(problem, e.nodes.wk_rms_mps2)
        mu = float(w @ y)
        sd = float(np.sqrt(w @ (y - mu) ** 2))
        yc, wc = y[~atom], w[~atom]
        line = None
        if wc.size and wc.sum() > 0:
            pc = wc / wc.sum()
            mc = float(pc @ yc)
            sc = float(np.sqrt(pc @ (yc - mc) ** 2))
            bw = max(1.06 * sc * (1.0 / np.sum(pc**2)) ** -0.2, 1e-6 * max(abs(mc), 1e-9))
            t = np.linspace(yc.min() - 4 * bw, yc.max() + 4 * bw, 400)
            dens = (wc[None, :] * np.exp(-0.5 * ((t[:, None] - yc[None, :]) / bw) ** 2)
                    ).sum(axis=1) / (bw * math.sqrt(2 * math.pi))
            line, = ax.plot(t, dens, label=f"{label}: mean {mu:.4f}, std {sd:.4f} m/s$^2$")
        color = line.get_color() if line is not None else None
        for ya, pa in zip(y[atom], w[atom], strict=True):
            stems.append((float(ya), float(pa), color, label))
        ax.axvline(e.statistics["objective"], ls=":", color=color)
    if stems:
        top = max(ax.get_ylim()[1], 1.0)
        for ya, pa, color, label in stems:
            ax.vlines(ya, 0.0, 0.8 * top, color=color, lw=2.0)
            ax.plot([ya], [0.8 * top], marker="v", color=color)
            ax.annotate(f"{label}: point mass {100 * pa:.1f} %", (ya, 0.8 * top),
                        textcoords="offset points", xytext=(4, 4), fontsize=7)
    ax.set_xlabel("ISO 2631-1 W_k-weighted RMS of the CG acceleration, m/s$^2$")
    ax.set_ylabel("density over the fleet")
    ax.set_title(f"comfort over the fleet ({problem.distribution.name or 'distribution'} on "
                 f"{problem.mass_range_kg[0]:,.0f}-{problem.mass_range_kg[1]:,.0f} kg); "
                 "dotted: objective"
                 + ("\nstems: point masses of the distribution (their probability)"
                    if stems else ""), fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def fig_static_height(problem: Problem, params: Mapping[str, BusParams]) -> Any:
    """Static spring height against mass over the physical range, with the window."""
    plt = _plt()
    lo, hi = problem.mass_range_kg
    m = np.linspace(lo, hi, 200)
    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    for label, p in params.items():
        h = static_state(p, m).height_m
        line, = ax.plot(m, h[:, 0], label=f"{label} (front)")
        if not np.allclose(h[:, 0], h[:, 2]):
            ax.plot(m, h[:, 2], ls="--", color=line.get_color(), label=f"{label} (rear)")
    lim = problem.limits
    for v in (lim.static_height_min_m, lim.static_height_max_m):
        ax.axhline(v, color="k", lw=0.8)
    ax.axvspan(*problem.band_kg, color="0.9", zorder=0, label="constraint band")
    ax.set_xlabel("sprung mass, kg")
    ax.set_ylabel("static spring height, m")
    ax.set_title("static height and the ride-height window", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def _relative_margins(e: Evaluation) -> list[float]:
    p = e.problem
    return [c.relative_margin(e.statistics[c.name], p.limits) for c in p.constraints]


def fig_margins(evals: Mapping[str, Evaluation]) -> Any:
    """Relative constraint margins (>= 0: met) of each design."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    names = list(next(iter(evals.values())).constraints)
    y = np.arange(len(names))
    h = 0.8 / max(1, len(evals))
    for i, (label, e) in enumerate(evals.items()):
        ax.barh(y + (i - (len(evals) - 1) / 2) * h, _relative_margins(e), height=h, label=label)
    ax.axvline(0.0, color="k", lw=0.8)
    ax.set_yticks(y, names, fontsize=8)
    ax.set_xlabel("relative margin (>= 0: constraint met)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def fig_convergence(history: list[tuple[int, int, float, float]], best: float) -> Any:
    """Objective of each SLSQP iterate against the evaluation count, by run."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    if history:
        h = np.array(history, dtype=float)
        for s in np.unique(h[:, 1]):
            sel = h[:, 1] == s
            ax.plot(h[sel, 0], h[sel, 2], ".-", lw=0.8, ms=3)
        feas = h[:, 3] <= 1e-6
        ax.plot(h[~feas, 0], h[~feas, 2], "x", color="r", ms=3, label="infeasible iterate")
    ax.axhline(best, color="k", ls=":", label=f"optimum {best:.5g}")
    ax.set_xlabel("design evaluations")
    ax.set_ylabel("objective, m/s$^2$")
    ax.set_title("convergence (one colour per SLSQP run)", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


# --------------------------------------------------------------------------- reports
def _problem_section(problem: Problem) -> str:
    d = problem.describe()
    dist = d["distribution"]
    lines = [
        f"- spring: {d['spring']}; the same spring and damper at all four corners unless a "
        "variable names an axle",
        f"- mass distribution: {dist['name']} truncated to {d['mass_range_kg'][0]:g}-"
        f"{d['mass_range_kg'][1]:g} kg ({dist['cut_probability']:.2%} of it cut off): mean "
        f"{dist['mean_kg']:.1f} kg, std {dist['std_kg']:.1f} kg",
        f"- constraint band: {d['band_kg'][0]:.1f}-{d['band_kg'][1]:.1f} kg (quantiles "
        f"{d['band_quantiles'][0]:g}-{d['band_quantiles'][1]:g})",
        f"- objective: {d['measure']}" + (f" (k = {d['k']:g})" if d["measure"] == "mean+kstd"
                                          else f" (q = {d['quantile']:g})"
                                          if d["measure"] == "quantile" else "")
        + " of the W_k-weighted RMS CG acceleration",
        f"- road: ISO 8608 G_d(n0) = {d['road']['gd_n0_m3']:g} m^3 (class "
        f"{d['road']['iso_class']}), {d['road']['speed_mps']:g} m/s, independent tracks, rear "
        f"delayed; RMS over {d['road']['band_hz'][0]:g}-{d['road']['band_hz'][1]:g} Hz",
        "- limits: " + ", ".join(f"{k} {v:g}" for k, v in d["limits"].items()),
        f"- mass quadrature: {d['mass_rule']['rule']}, {d['mass_rule']['nodes']} nodes",
    ]
    return "\n".join(lines)


def _stats_rows(cols: Mapping[str, Mapping[str, float]]) -> list[list[Any]]:
    keys = list(next(iter(cols.values())))
    return [[k] + [c[k] for c in cols.values()] for k in keys]


def _verify_section(verify: VerifyResult) -> str:
    rows = []
    for name, v in verify.designs.items():
        for key in v.linear:
            if key == "objective":
                continue
            rel = v.relative_difference[key]
            rows.append([name, key, v.linear[key], v.nonlinear[key],
                         None if rel is None else f"{rel:+.2%}"])
    s = verify.settings
    return (f"Nonlinear MuJoCo model on ISO 8608 class {s['iso_class']} roads (one road per "
            f"mass, independent tracks, {s['window_s']:g} s window after {s['settle_s']:g} s), "
            f"{s['n']} masses drawn from the distribution (seed {s['seed']}); the linear "
            "column is the linear model at the same masses.\n\n"
            + _table(["design", "statistic", "linear", "nonlinear", "difference"], rows))


def run_report(result: DesignResult, command: str, verify: VerifyResult | None = None
               ) -> dict[str, Callable[[Path], None]]:
    """The files of ``busuq design run --out DIR``: ``design.json``, ``design.toml`` (the
    optimum as a preset), ``report.md`` and its figures."""
    p = result.problem
    best_params = p.params_for(result.design)
    data = result.to_dict()
    if verify is not None:
        data["verify"] = verify.to_dict()
    figs = {
        "comfort_pdf.png": fig_comfort_pdf(p, {"baseline": result.baseline,
                                               "optimum": result.best}),
        "static_height.png": fig_static_height(p, {"baseline": p.baseline,
                                                   "optimum": best_params}),
        "margins.png": fig_margins({"baseline": result.baseline, "optimum": result.best}),
        "convergence.png": fig_convergence(result.history, result.best.objective),
    }
    base_design = result.baseline.design
    var_rows = [[v.path, base_design.get(v.path), result.design[v.path],
                 f"{v.lower:g}-{v.upper:g}"] for v in p.variables]
    imp = result.improvement()
    md = [
        "# busuq design: robust air-suspension optimum",
        "",
        f"Command: `{command}`",
        "",
        "## Problem",
        _problem_section(p),
        "",
        "## Design",
        _table(["variable", "baseline", "optimum", "bounds"], var_rows),
        "",
        "Preset of the optimum: `design.toml` (every command takes `--preset design.toml`).",
        "",
        "## Statistics",
        _table(["statistic", "baseline", "optimum"],
               _stats_rows({"baseline": result.baseline.statistics,
                            "optimum": result.best.statistics})),
        "",
        f"Objective {imp['objective']:+.2%}, mean {imp['wk_rms_mean_mps2']:+.2%}, std "
        f"{imp['wk_rms_std_mps2']:+.2%} against the baseline. The last five statistics are "
        "the worst over the constraint band.",
        "",
        "## Constraints (optimum)",
        _table(["constraint", "value", "limit", "margin", "active"],
               [[k, c["value"], c["limit"], c["margin"], c["active"]]
                for k, c in result.best.constraints.items()]),
        "",
        f"Optimiser: {result.method}, {result.evaluations} design evaluations, "
        f"{result.wall_s:.1f} s wall time (shared machine)."
        + (f" Masses added to the constraint set by the exchange step: "
           f"{', '.join(f'{m:.0f}' for m in result.added_masses_kg)} kg."
           if result.added_masses_kg else ""),
        "",
        "![comfort over the fleet](comfort_pdf.png)",
        "",
        "![static height](static_height.png)",
        "",
        "![constraint margins](margins.png)",
        "",
        "![convergence](convergence.png)",
        "",
    ]
    if verify is not None:
        md += ["## Nonlinear check", _verify_section(verify), ""]
    files: dict[str, Callable[[Path], None]] = {
        "design.json": json_writer(data),
        "design.toml": _text("# busuq design optimum (" + command.replace("\n", " ")
                             + ")\n" + to_toml(best_params)),
        "report.md": _text("\n".join(md)),
    }
    files.update({k: _savefig(f) for k, f in figs.items()})
    return files


def fig_compare_violation(violated: Mapping[str, Mapping[str, float]]) -> Any:
    """Probability of the truth for which each optimum violates each constraint."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    names = list(next(iter(violated.values())))
    y = np.arange(len(names))
    h = 0.8 / max(1, len(violated))
    for i, (label, v) in enumerate(violated.items()):
        ax.barh(y + (i - (len(violated) - 1) / 2) * h, [100 * v[n] for n in names], height=h,
                label=f"optimal under {label}")
    ax.set_yticks(y, names, fontsize=8)
    ax.set_xlabel("probability of the true fleet violating the constraint, %")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def compare_report(result: CompareResult, command: str
                   ) -> dict[str, Callable[[Path], None]]:
    """The files of ``busuq design compare --out DIR``: ``compare.json``, ``report.md`` and
    its figures (the problem section is the truth's, with what it loses to the mass
    range)."""
    data = result.to_dict()
    truth_problem = result.truth_problem
    names = [c.name for c in truth_problem.constraints]
    params = {name: r.problem.params_for(r.design) for name, r in result.optima.items()}
    rows = []
    for name, o in data["optima"].items():
        s_own, s_real = o["under_own"]["statistics"], o["under_real"]["statistics"]
        vp = o["under_real"]["violated_probability"]
        rows.append([name, s_own["objective"], s_real["objective"], s_real["wk_rms_mean_mps2"],
                     s_real["wk_rms_std_mps2"], *(s_real[k] for k in names),
                     f"{max(vp.values()):.2%} ({max(vp, key=vp.get)})"])
    margin_rows = [[name] + [o["under_real"]["constraints"][k]["margin"] for k in names]
                   for name, o in data["optima"].items()]
    design_rows = [[name] + list(o["design"].values()) for name, o in data["optima"].items()]
    first = next(iter(data["optima"].values()))
    md = [
        "# busuq design compare: optimise under each distribution, judge under "
        f"`{result.truth}`",
        "",
        f"Command: `{command}`",
        "",
        "## Problem",
        _problem_section(truth_problem),
        "",
        "## Optima",
        _table(["designed under"] + list(first["design"]), design_rows),
        "",
        f"## Judged under {result.truth}",
        _table(["designed under", "objective (own)", f"objective ({result.truth})", "mean",
                "std", *names, "largest violated probability"], rows),
        "",
        f"Constraint margins under {result.truth} (>= 0: met; heights in m, the others "
        "relative):",
        "",
        _table(["designed under"] + names, margin_rows),
        "",
        f"{result.wall_s:.1f} s wall time (shared machine).",
        "",
        "![violated probability](compare_violation.png)",
        "",
        "![static heights](compare_static_height.png)",
        "",
    ]
    return {
        "compare.json": json_writer(data),
        "report.md": _text("\n".join(md)),
        "compare_violation.png": _savefig(fig_compare_violation(result.violated)),
        "compare_static_height.png": _savefig(fig_static_height(truth_problem, params)),
    }


def _describe(problem: Problem, name: str) -> str:
    return next(c.description or c.name for c in problem.constraints if c.name == name)


def fig_pareto(result: ParetoResult, marks: Mapping[str, Evaluation]) -> Any:
    """The NSGA-II front with marked designs."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    second = result.second
    if result.front:
        x = [e.statistics[second] for e in result.front]
        y = [e.statistics["objective"] for e in result.front]
        ax.plot(x, y, "o-", ms=3, lw=0.8, label="NSGA-II front")
    for (label, e), mk in zip(marks.items(), ("s", "*", "^", "v"), strict=False):
        ax.plot(e.statistics[second], e.statistics["objective"], mk, ms=9, label=label)
    ax.set_xlabel(f"{second}: worst over the band of the {_describe(result.problem, second)}",
                  fontsize=8)
    ax.set_ylabel("robust comfort objective, m/s$^2$")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def pareto_marks(result: ParetoResult, marks: Mapping[str, Evaluation]
                 ) -> dict[str, dict[str, Any]]:
    """The ``marks`` object of ``busuq design pareto --json``: each marked design and its
    two objectives."""
    return {k: {"design": e.design, "objective": e.statistics["objective"],
                result.second: e.statistics[result.second]} for k, e in marks.items()}


def pareto_report(result: ParetoResult, marks: Mapping[str, Evaluation], command: str
                  ) -> dict[str, Callable[[Path], None]]:
    """The files of ``busuq design pareto --out DIR``: ``pareto.json``, ``report.md`` and
    the front's figure, with ``marks`` (e.g. the baseline and the single-objective
    optimum) marked."""
    second = result.second
    data = result.to_dict()
    data["marks"] = pareto_marks(result, marks)
    rows = [[i, e.statistics["objective"], e.statistics[second]]
            + list(e.design.values()) for i, e in enumerate(result.front)]
    names = list(result.front[0].design) if result.front else []
    md = [
        f"# busuq design pareto: robust comfort against {second} (NSGA-II)",
        "",
        f"Command: `{command}`",
        "",
        "## Problem",
        _problem_section(result.problem),
        "",
        f"The limit of {second} ({_describe(result.problem, second)}) is the second "
        "objective here, not a constraint; every other constraint holds on the front.",
        "",
        _table(["#", "objective", second] + names, rows),
        "",
        "Marked: " + "; ".join(f"{k}: objective {e.statistics['objective']:.5g}, {second} "
                               f"{e.statistics[second]:.4g}" for k, e in marks.items()),
        "",
        f"{result.evaluations} design evaluations, {result.wall_s:.1f} s wall time (shared "
        "machine).",
        "",
        "![front](pareto.png)",
        "",
    ]
    return {"pareto.json": json_writer(data), "report.md": _text("\n".join(md)),
            "pareto.png": _savefig(fig_pareto(result, marks))}
