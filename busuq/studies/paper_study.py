"""The paper's section-4 study in one call: Real vs Ass1 vs Ass2 (``busuq uq paper``).

For each of the three mass distributions:

- masses by acceptance-rejection sampling (the paper's method; acceptance rates reported),
  simulated under the 0.05 m, 1 Hz sine for 5 s: response bundles (Fig. 12), KDE PDFs at
  1.4, 2.8 and 4.1 s (Fig. 13) and mean / quantile envelopes (Fig. 14);
- a polynomial chaos expansion (Gauss-Hermite quadrature on a standard normal germ, 20 model
  evaluations by default, checked on 20 independent ones: its validation error) for the
  Table 4 analogue (MVR = max over time of |mean|, MMR = max over time of the variance),
  cross-checked against the sampled estimate;
- the same Table 4 with the rear wheels delayed by wheelbase / speed (8.85 m at the paper's
  16.67 m/s: 0.53 s), beside the paper's in-phase excitation, and the peak CG acceleration of
  one bus at the Real mean mass under both;
- the FRF uncertainty 0.1-30 Hz (Fig. 15) from the linearised model at every sampled mass and
  the PDFs of the peaks near the body and wheel-hop resonances (Fig. 16).

Outputs in ``out_dir``: PNG figures, ``results.json`` (every number) and ``report.md``.

Modelling assumptions that change the results (stated in the report):

- the mass distributions are of the *total* bus mass (identified from telematics, paper
  Sec. 3) and are used as the sprung mass m_s as they are, without subtracting the four
  unsprung masses (4 x 435 kg in Table 1), as the paper does;
- the paper's sine excites all four wheels in phase (the paper states no delay between the
  axles), so Table 4 is for a bus whose body is shaken in pure heave; a bus driving over a
  sinusoidal road profile meets it at the rear wheels wheelbase / speed later, which at
  1 Hz and 16.67 m/s is nearly half a period: the body then pitches instead, and the CG
  acceleration is several times smaller (the report's second table).
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from busuq import uq
from busuq.envs.params import MASS_RANGE_KG, BusParams
from busuq.studies.uq_study import (
    PAPER_INSTANTS_S,
    RESPONSE_LABELS,
    RESPONSES,
    UQRun,
    frf_bundle,
    mass_input,
    run_uq,
    table4,
)
from busuq.utils.atomic import atomic_open, atomic_path, jsonable, write_json

DISTS = ("real", "ass1", "ass2")
LABELS = {"real": "Real", "ass1": "Ass1", "ass2": "Ass2"}
COLORS = {"real": "tab:red", "ass1": "tab:blue", "ass2": "tab:green"}
#: Frequency grid of the paper's FRF study: 0.1 Hz steps up to 30 Hz.
FRF_FREQS_HZ = np.round(np.arange(1, 301) * 0.1, 10)
#: Bands searched for the resonance peaks (Fig. 16): body modes and wheel hop, Hz.
PEAK_BANDS_HZ = {"body": (0.5, 2.5), "wheel_hop": (4.0, 12.0)}
#: The paper's Table 4 as printed (its wheel-load row is not physically consistent).
PAPER_TABLE4 = {
    "cg_accel_mps2": {"real": (17.09, 7.45), "ass1": (18.00, 7.75), "ass2": (17.24, 7.50)},
    "deflection_m": {"real": (0.31, 0.86), "ass1": (0.32, 0.89), "ass2": (0.31, 0.87)},
    "wheel_load_n": {"real": (322_171_837, 22_825), "ass1": (350_493_663, 23_868),
                     "ass2": (326_983_850, 22_996)},
}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> str:
    plt = _plt()
    try:
        with atomic_path(path, suffix=".png") as tmp:
            fig.savefig(tmp, dpi=110, format="png")
    finally:
        plt.close(fig)
    return path.name


def plot_envelopes(runs: dict[str, UQRun], path: Path) -> str:
    """Mean and 5-95 % envelopes (sampled runs) or mean +- 2 std (PCE) over time (Fig. 14)."""
    plt = _plt()
    fig, axes = plt.subplots(len(RESPONSES), 1, figsize=(9, 9), sharex=True)
    for name, run in runs.items():
        c = COLORS.get(name, None)
        t = run.time_s
        for j, resp in enumerate(RESPONSES):
            ax = axes[j]
            ax.plot(t, run.mean[:, j], color=c, lw=1.2, label=f"{LABELS.get(name, name)} mean")
            if run.outputs is not None:
                lo, hi = np.quantile(run.outputs[:, :, j], [0.05, 0.95], axis=0)
                band = "5-95 %"
            else:
                sd = np.sqrt(np.maximum(run.variance[:, j], 0))
                lo, hi = run.mean[:, j] - 2 * sd, run.mean[:, j] + 2 * sd
                band = "±2σ"
            ax.fill_between(t, lo, hi, color=c, alpha=0.18, lw=0,
                            label=f"{LABELS.get(name, name)} {band}")
            ax.set_ylabel(RESPONSE_LABELS[resp], fontsize=8)
            ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, ncol=3)
    axes[-1].set_xlabel("time (s)")
    fig.suptitle("Uncertainty envelopes of the responses (cf. paper Fig. 14)")
    fig.tight_layout()
    return _save(fig, path)


def _plot_mass_pdfs(dists: dict[str, uq.Distribution], samples: dict[str, np.ndarray],
                    path: Path) -> str:
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    x = np.linspace(5_000, 26_000, 800)
    axes[0].hist(samples["real"], bins=40, density=True, color="0.8",
                 label="rejection samples of Real")
    axes[0].plot(x, dists["real"].pdf(x), color=COLORS["real"],
                 label="Real: moment-consistent skew normal")
    published = uq.SkewNormal(14_696.0, 1_737.0, -0.3667)
    axes[0].plot(x, published.pdf(x), "k--", lw=1,
                 label="paper's printed triple (inconsistent)")
    axes[0].plot(x, uq.Normal(15_742.0, 1_773.0).pdf(x), color="tab:purple", lw=1,
                 label="normal fit N(15,742, 1,773)")
    axes[0].set_title("Sprung-mass distribution (cf. Fig. 9)")
    for name in DISTS:
        axes[1].plot(x, dists[name].pdf(x), color=COLORS[name], label=LABELS[name])
    axes[1].set_title("Real vs assumed densities (cf. Fig. 10)")
    for ax in axes:
        ax.set_xlabel("sprung mass (kg)")
        ax.set_ylabel("probability density (1/kg)")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)


def _plot_bundles(run: UQRun, path: Path, k: int = 60) -> str:
    plt = _plt()
    from matplotlib import cm, colors

    idx = np.linspace(0, run.outputs.shape[0] - 1, min(k, run.outputs.shape[0])).astype(int)
    norm = colors.Normalize(run.masses_kg.min(), run.masses_kg.max())
    cmap = cm.viridis
    fig, axes = plt.subplots(len(RESPONSES), 1, figsize=(9, 9), sharex=True)
    for j, resp in enumerate(RESPONSES):
        for i in idx:
            axes[j].plot(run.time_s, run.outputs[i, :, j], lw=0.6,
                         color=cmap(norm(run.masses_kg[i])))
        axes[j].set_ylabel(RESPONSE_LABELS[resp], fontsize=8)
        axes[j].grid(alpha=0.3)
    axes[-1].set_xlabel("time (s)")
    fig.colorbar(cm.ScalarMappable(norm=norm, cmap=cmap), ax=axes, label="sprung mass (kg)")
    fig.suptitle("Responses of sampled masses, Real distribution (cf. Fig. 12)")
    return _save(fig, path)


def _plot_pdfs_at(pdfs: dict[str, dict], path: Path) -> str:
    plt = _plt()
    fig, axes = plt.subplots(len(RESPONSES), len(PAPER_INSTANTS_S), figsize=(12, 9))
    for j, resp in enumerate(RESPONSES):
        for k, t in enumerate(PAPER_INSTANTS_S):
            ax = axes[j, k]
            for name in DISTS:
                p = pdfs[name][resp]
                ax.plot(p["grid"][k], p["pdf"][k], color=COLORS[name], label=LABELS[name])
            ax.set_title(f"t = {t} s", fontsize=9)
            ax.set_xlabel(RESPONSE_LABELS[resp], fontsize=7)
            ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("PDFs of the responses at fixed instants (cf. Fig. 13)")
    fig.tight_layout()
    return _save(fig, path)


def _plot_frf(freqs: np.ndarray, bundle: dict[str, np.ndarray], masses: np.ndarray,
              path: Path) -> str:
    plt = _plt()
    fig, axes = plt.subplots(len(RESPONSES), 1, figsize=(9, 9), sharex=True)
    idx = np.linspace(0, masses.size - 1, min(60, masses.size)).astype(int)
    units = {"cg_accel_mps2": "(m/s²)/m", "deflection_m": "m/m", "wheel_load_n": "N/m"}
    for j, resp in enumerate(RESPONSES):
        a = bundle[resp]
        for i in idx:
            axes[j].plot(freqs, a[i], color="0.7", lw=0.4)
        lo, hi = np.quantile(a, [0.05, 0.95], axis=0)
        axes[j].fill_between(freqs, lo, hi, color=COLORS["real"], alpha=0.25, label="5-95 %")
        axes[j].plot(freqs, a.mean(axis=0), color=COLORS["real"], label="mean")
        axes[j].set_yscale("log")
        axes[j].set_ylabel(f"|H| {resp.split('_')[0]} {units[resp]}", fontsize=8)
        axes[j].grid(alpha=0.3, which="both")
    axes[0].legend(fontsize=8)
    axes[-1].set_xlabel("frequency (Hz)")
    fig.suptitle("FRF uncertainty, Real distribution, 0.1-30 Hz (cf. Fig. 15)")
    fig.tight_layout()
    return _save(fig, path)


def _plot_peaks(peaks: dict[str, dict[str, Any]], path: Path) -> str:
    plt = _plt()
    fig, axes = plt.subplots(len(RESPONSES), 2, figsize=(11, 9))
    for j, resp in enumerate(RESPONSES):
        for k, band in enumerate(PEAK_BANDS_HZ):
            ax = axes[j, k]
            for name in DISTS:
                p = peaks[name][resp][band]
                ax.plot(p["value_grid"], p["value_pdf"], color=COLORS[name], label=LABELS[name])
            lo, hi = PEAK_BANDS_HZ[band]
            ax.set_title(f"{band} peak ({lo}-{hi} Hz)", fontsize=9)
            ax.set_xlabel(f"peak |H| of {resp}", fontsize=7)
            ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("PDFs of the FRF peaks near the resonances (cf. Fig. 16)")
    fig.tight_layout()
    return _save(fig, path)


def _jsonable(obj: Any) -> Any:
    """JSON types, a non-finite number as null (:func:`busuq.utils.atomic.jsonable`)."""
    return jsonable(obj)


def run_paper_study(out_dir: str | os.PathLike, *, params: BusParams | None = None,
                    samples: int = 500, pce_evaluations: int = 20, seed: int = 2023,
                    progress: bool = True,
                    mass_range_kg: tuple[float, float] | None = None) -> dict[str, Any]:
    """Run the whole study and write figures, ``results.json`` and ``report.md``.

    Args:
        out_dir: output folder (created).
        params: bus parameters (default Table 1).
        samples: rejection-sampled masses per distribution (bundles, PDFs, envelopes, FRFs).
        pce_evaluations: model evaluations of each PCE (Table 4).
        seed: seed of every random draw; each distribution gets its own child seed.
        mass_range_kg: truncate every distribution to ``(lo, hi)`` kg (default: as given,
            as the paper did); the probability each puts outside the bus's physical range
            is reported either way.

    Returns:
        The JSON-able summary (also in ``results.json``).
    """
    from tqdm.auto import tqdm

    from busuq.envs.roads import PAPER_SPEED_MPS, rear_delay_s, sine_road
    from busuq.envs.simulate import simulate

    t_start = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    params = params or BusParams()
    road = sine_road(0.05, 1.0)
    delay_s = rear_delay_s(params.wheelbase_m, PAPER_SPEED_MPS)
    delayed_road = sine_road(0.05, 1.0, rear_delay_s=delay_s)
    duration = 5.0
    seeds = np.random.SeedSequence(seed).spawn(2 * len(DISTS))
    mc: dict[str, UQRun] = {}
    pce: dict[str, UQRun] = {}
    pce_delayed: dict[str, UQRun] = {}
    steps = tqdm(total=3 * len(DISTS) + 3, desc="busuq uq paper", disable=not progress)
    for k, name in enumerate(DISTS):
        s_mc = int(seeds[2 * k].generate_state(1)[0])
        s_pce = int(seeds[2 * k + 1].generate_state(1)[0])
        mc[name] = run_uq(name, "mc", samples, seed=s_mc, road=road, duration_s=duration,
                          params=params, sampler="rejection", mass_range_kg=mass_range_kg)
        steps.update()
        pce[name] = run_uq(name, "pce", pce_evaluations, seed=s_pce, road=road,
                           duration_s=duration, params=params, mass_range_kg=mass_range_kg)
        steps.update()
        pce_delayed[name] = run_uq(name, "pce", pce_evaluations, seed=s_pce,
                                   road=delayed_road, duration_s=duration, params=params,
                                   mass_range_kg=mass_range_kg)
        steps.update()
    dists = {name: mass_input(name, params, mass_range_kg)[0] for name in DISTS}
    figures = [_plot_mass_pdfs(dists, {n: r.masses_kg for n, r in mc.items()},
                               out / "fig09_10_mass_pdfs.png"),
               _plot_bundles(mc["real"], out / "fig12_response_bundles.png")]
    pdfs = {name: {resp: uq.pdfs_at(run.time_s, run.outputs[:, :, j], PAPER_INSTANTS_S)
                   for j, resp in enumerate(RESPONSES)} for name, run in mc.items()}
    figures.append(_plot_pdfs_at(pdfs, out / "fig13_pdfs_at_instants.png"))
    figures.append(plot_envelopes(mc, out / "fig14_envelopes.png"))
    steps.update()
    frf = {name: frf_bundle(params, run.masses_kg, FRF_FREQS_HZ) for name, run in mc.items()}
    peaks = {name: {resp: {band: uq.peak_statistics(FRF_FREQS_HZ, frf[name][resp], rng)
                           for band, rng in PEAK_BANDS_HZ.items()}
                    for resp in RESPONSES} for name in DISTS}
    figures.append(_plot_frf(FRF_FREQS_HZ, frf["real"], mc["real"].masses_kg,
                             out / "fig15_frf_uncertainty.png"))
    figures.append(_plot_peaks(peaks, out / "fig16_peak_pdfs.png"))
    steps.update()
    t4_pce, t4_mc = table4(pce), table4(mc)
    one_mass = float(dists["real"].mean())
    one_bus_peak = {label: float(np.max(np.abs(simulate(
        np.array([one_mass]), r, duration, params=params)["cg_accel_mps2"])))
        for label, r in (("in_phase", road), ("rear_delay", delayed_road))}
    summary = {
        "study": "busuq uq paper",
        "road": road.describe(), "duration_s": duration, "corner": "fl",
        "samples_per_distribution": samples, "pce_evaluations": pce_evaluations, "seed": seed,
        "distributions": {name: {"mean_kg": d.mean(), "std_kg": d.std(),
                                 "skewness": d.skewness(), "kind": d.kind,
                                 "acceptance_rate": mc[name].summary["mc"]["acceptance_rate"],
                                 "truncated_probability":
                                     mc[name].summary["mass_kg"]["truncated_probability"],
                                 **{k: mc[name].summary["mass_kg"][k] for k in
                                    ("physical_range_kg", "outside_physical_range_probability",
                                     "mass_range_kg")}}
                          for name, d in dists.items()},
        "mass_range_kg": None if mass_range_kg is None else list(mass_range_kg),
        "table4_pce": t4_pce, "table4_mc": t4_mc,
        "pce": {name: r.summary["pce"] for name, r in pce.items()},
        "assumptions": {
            "sprung_mass": "the total bus mass of each distribution is used as the sprung "
                           "mass, the unsprung masses are not subtracted (as the paper)",
            "unsprung_mass_total_kg": 2 * (params.front.unsprung_mass_kg
                                           + params.rear.unsprung_mass_kg),
            "excitation": "Table 4 (table4_pce): all four wheels in phase, as the paper; "
                          "rear_delay: the rear wheels wheelbase / speed later",
        },
        "rear_delay": {
            "speed_mps": PAPER_SPEED_MPS, "wheelbase_m": params.wheelbase_m,
            "delay_s": delay_s, "road": delayed_road.describe(),
            "table4_pce": table4(pce_delayed),
            "pce": {name: r.summary["pce"] for name, r in pce_delayed.items()},
            "peak_cg_accel_mps2_at_real_mean": {"mass_kg": one_mass, **one_bus_peak},
        },
        "paper_table4": PAPER_TABLE4,
        "pdfs_at_instants_s": list(PAPER_INSTANTS_S),
        "pdf_modes": {name: {resp: {str(t): float(p["grid"][k][np.argmax(p["pdf"][k])])
                                    for k, t in enumerate(PAPER_INSTANTS_S)}
                             for resp, p in d.items()} for name, d in pdfs.items()},
        "frf_peaks": {name: {resp: {band: {
            "frequency_hz_mean": float(np.mean(p["peak_frequency_hz"])),
            "frequency_hz_std": float(np.std(p["peak_frequency_hz"])),
            "value_mean": float(np.mean(p["peak_value"])),
            "value_std": float(np.std(p["peak_value"]))}
            for band, p in bands.items()} for resp, bands in r.items()}
            for name, r in peaks.items()},
        "figures": figures,
        "wall_time_s": None,
    }
    summary["wall_time_s"] = time.perf_counter() - t_start
    summary = _jsonable(summary)
    write_json(out / "results.json", summary)
    _write_report(summary, out / "report.md")
    steps.update()
    steps.close()
    return summary


def _table4_lines(t4: dict[str, Any]) -> list[str]:
    lines = ["| response | Real MVR | Real MMR | Ass1 MVR (RE) | Ass1 MMR (RE) | Ass2 MVR (RE) "
             "| Ass2 MMR (RE) |", "|---|---|---|---|---|---|---|"]
    for resp, row in t4.items():
        r = row["real"]
        cells = [f"{r['mvr']:.4g}", f"{r['mmr']:.4g}"]
        for name in ("ass1", "ass2"):
            a = row[name]
            cells += [f"{a['mvr']:.4g} ({100 * a['mvr_re']:+.1f} %)",
                      f"{a['mmr']:.4g} ({100 * a['mmr_re']:+.1f} %)"]
        lines.append(f"| {resp} | " + " | ".join(cells) + " |")
    return lines


def _validation_line(studies: dict[str, dict[str, Any]]) -> str:
    """One sentence: what the PCE validation error is, and its values per study and dist."""
    n_val = sorted({p["n_validation"] for pce in studies.values() for p in pce.values()})
    parts = [f"{label}: " + "; ".join(
        f"{LABELS[n]} " + ", ".join(f"{k} {v:.1e}" for k, v in p["validation_error"].items())
        for n, p in pce.items()) for label, pce in studies.items()]
    return ("PCE validation error, the relative generalisation error E[(y - y_PCE)^2] / "
            f"Var[y] estimated from {'/'.join(map(str, n_val))} independent simulations at "
            "masses drawn from each distribution (not used by the fit), pooled over time per "
            "response: " + ". ".join(parts) + ".")


def _write_report(s: dict[str, Any], path: Path) -> None:
    lines = ["# busuq uq paper: Real vs Ass1 vs Ass2", ""]
    lines += [f"Road: {s['road']}, {s['duration_s']} s; responses at the front-left corner; "
              f"{s['samples_per_distribution']} rejection-sampled masses and a "
              f"{s['pce_evaluations']}-evaluation PCE per distribution; seed {s['seed']}; "
              f"wall time {s['wall_time_s']:.0f} s.", ""]
    rng_kg = s.get("mass_range_kg")
    cut_to = (f"{rng_kg[0]:,.0f}-{rng_kg[1]:,.0f}" if rng_kg
              else f"{MASS_RANGE_KG[0]:,.0f}-{MASS_RANGE_KG[1]:,.0f}")
    phys = next(iter(s["distributions"].values()))["physical_range_kg"]
    lines += ["## Mass distributions (Figs. 9-10)", "",
              ("Propagated as given, as the paper did" if not rng_kg else
               f"Truncated to {cut_to} kg (`--mass-range`)")
              + f"; the last column is the probability each distribution (as given) puts on "
              f"buses outside the physical range {phys[0]:,.0f}-{phys[1]:,.0f} kg (empty to "
              "fully laden).", "",
              "| | mean (kg) | std (kg) | skewness | rejection acceptance | truncated to "
              f"{cut_to} kg | outside {phys[0]:,.0f}-{phys[1]:,.0f} kg |",
              "|---|---|---|---|---|---|---|"]
    for name, d in s["distributions"].items():
        lines.append(f"| {LABELS[name]} | {d['mean_kg']:,.0f} | {d['std_kg']:,.0f} | "
                     f"{d['skewness']:+.3f} | {d['acceptance_rate']:.3f} | "
                     f"{d['truncated_probability']:.2e} | "
                     f"{d['outside_physical_range_probability']:.2%} |")
    lines += ["", "![mass pdfs](fig09_10_mass_pdfs.png)", ""]
    d = s["rear_delay"]
    pk = d["peak_cg_accel_mps2_at_real_mean"]
    lines += ["## Assumptions that change the results", "",
              "- **Sprung mass = total bus mass.** The distributions are of the total mass "
              "identified from telematics (paper Sec. 3); like the paper, busuq uses them as the "
              "sprung mass m_s without subtracting the four unsprung masses "
              f"({s['assumptions']['unsprung_mass_total_kg']:,.0f} kg in all, Table 1), so "
              "every sprung mass is that much heavier than the body of a bus of that total "
              "mass.",
              "- **In-phase excitation.** The paper's 0.05 m, 1 Hz sine drives all four wheels "
              "in phase (it states no delay between the axles), so Table 4 below is for a body "
              "shaken in pure heave. A bus driving over a sinusoidal road meets it at the rear "
              f"wheels wheelbase / speed later ({d['wheelbase_m']:.3g} m at "
              f"{d['speed_mps']:.4g} m/s: {d['delay_s']:.3f} s, about half a period at 1 Hz), "
              "and the body then pitches instead: at the Real mean mass "
              f"({pk['mass_kg']:,.0f} kg) the peak CG acceleration is "
              f"{pk['in_phase']:.3g} m/s² in phase and {pk['rear_delay']:.3g} m/s² with the "
              "delay. The second table below is the same study with the delay.", ""]
    lines += ["## Table 4 analogue (PCE; MVR = max over t of |mean|, MMR = max over t of "
              "variance)", "", "All wheels in phase (the paper's excitation):", ""]
    lines += _table4_lines(s["table4_pce"])
    lines += ["", f"Rear wheels delayed by {d['delay_s']:.3f} s (wheelbase / "
              f"{d['speed_mps']:.4g} m/s), the same PCE and seeds:", ""]
    lines += _table4_lines(d["table4_pce"])
    lines += ["", "Cross-check, the in-phase table from the rejection-sampled runs (sampling "
              "error included):", "", "| response | Real MVR | Real MMR | Ass1 MVR | Ass1 MMR | "
              "Ass2 MVR | Ass2 MMR |", "|---|---|---|---|---|---|---|"]
    for resp, row in s["table4_mc"].items():
        lines.append(f"| {resp} | " + " | ".join(
            f"{row[n]['mvr']:.4g} | {row[n]['mmr']:.4g}" for n in DISTS) + " |")
    lines += ["", _validation_line({"in phase": s["pce"], "delayed": d["pce"]}), ""]
    lines += ["## Figures", "",
              "![bundles](fig12_response_bundles.png)", "",
              "![pdfs at instants](fig13_pdfs_at_instants.png)", "",
              "![envelopes](fig14_envelopes.png)", "",
              "![frf](fig15_frf_uncertainty.png)", "",
              "![peaks](fig16_peak_pdfs.png)", ""]
    lines += ["## FRF peaks (Fig. 16), Real", "", "| response | band | peak frequency (Hz) "
              "mean ± std | peak value mean ± std |", "|---|---|---|---|"]
    for resp, bands in s["frf_peaks"]["real"].items():
        for band, p in bands.items():
            lines.append(f"| {resp} | {band} | {p['frequency_hz_mean']:.3f} ± "
                         f"{p['frequency_hz_std']:.3f} | {p['value_mean']:.4g} ± "
                         f"{p['value_std']:.3g} |")
    lines += ["", "## What cannot be reproduced from the paper, and why", "",
              "- **The published skew-normal triple** (location 14,696 kg, scale 1,737 kg, "
              "skewness -0.3667) contradicts the paper's own mean 15,742 kg and std 1,773 kg: "
              "with a negative shape the mean lies below the location, and the triple read as "
              "(loc, scale, shape) has mean 14,219 kg. busuq's `real` is the skew normal "
              "matching the reported mean, std and skewness -0.3667 (read as the sample "
              "skewness): loc 17,424 kg, scale 2,444 kg, shape -1.706. The dashed curve in "
              "Fig. 9 is the printed triple.",
              "- **Table 4's numbers.** The paper reports MVR/MMR of acceleration 17.09 / 7.45, "
              "deflection 0.31 / 0.86 and wheel load 322,171,837 / 22,825 (Real). The "
              "wheel-load row reads as a mean of 3.2e8 N and a variance of 2.3e4 N² (a "
              "standard deviation of 151 N for a mean of 322 MN): the columns appear swapped "
              "or mislabelled (3.2e8 N² would be a variance of a ~18 kN standard deviation), "
              "and a deflection variance of 0.86 m² exceeds any physical stroke. The paper "
              "also gives no body inertias, no initial conditions and no sign conventions "
              "(its damper and tyre forces are printed with non-restoring signs), so absolute "
              "values cannot be matched; busuq reports its own values from Table 1 plus the "
              "documented assumptions. The paper's values are in `results.json` under "
              "`paper_table4` for reference.",
              "- **Relative errors.** The paper finds the largest relative error (9 %) for the "
              "wheel load under Ass1. The table above gives busuq's relative errors of Ass1 "
              "and Ass2 against Real for the same responses; their signs follow from the "
              "distributions (Ass1 and Ass2 have a lower mean mass than Real).",
              "- **FRF.** The paper's FRF is built from a sweep of sine simulations; busuq uses "
              "the exact linearised FRF at each sampled mass (0.1-30 Hz, 0.1 Hz steps), which "
              "the tests show matches small-amplitude steady-state simulations within 1 %.",
              ""]
    with atomic_open(path) as fh:
        fh.write("\n".join(lines))
