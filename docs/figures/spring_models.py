"""Figures and the table of docs/model.md's spring-model section.

    python docs/figures/spring_models.py [--out docs/figures]

Writes ``orifice_dynamic_stiffness.png`` (storage stiffness and equivalent damping of an
orifice-connected reservoir against frequency, for several conductances) and prints the
Markdown table of static height, stiffness and bounce frequency over the mass range.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from busuq.envs.airspring import static_state
from busuq.envs.linear import modal_analysis
from busuq.envs.params import BusParams, load_preset, with_overrides


def both(base: BusParams, **kw) -> BusParams:
    return with_overrides(base, {f"{ax}.air_spring.{k}": v for ax in ("front", "rear")
                                 for k, v in kw.items()})


def table() -> str:
    variants = {"Table 1, closed chamber": BusParams(),
                "Table 1 + 20 L auxiliary volume (closed)": both(BusParams(),
                                                                 auxiliary_volume_m3=0.02),
                "levelled at 0.28 m (`--preset levelled`)": load_preset("levelled"),
                "levelled at 0.28 m + 20 L auxiliary volume": both(load_preset("levelled"),
                                                                   auxiliary_volume_m3=0.02)}
    masses = [12_200.0, 14_150.0, 16_100.0, 18_050.0, 20_000.0]
    rows = ["| spring | " + " | ".join(f"{m:,.0f} kg" for m in masses) + " |",
            "|---|" + "---|" * len(masses)]
    for name, p in variants.items():
        cells = []
        for m in masses:
            s = static_state(p, m)
            f = {md.name: md.frequency_hz for md in modal_analysis(p, m)}["bounce"]
            cells.append(f"{1e3 * s.height_m[0]:.0f} mm / {1e-3 * s.stiffness_n_per_m[0]:.0f}"
                         f" kN/m / {f:.3f} Hz")
        rows.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(rows)


def plot(out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from busuq.utils.atomic import atomic_path

    f = np.logspace(-2, 2, 500)
    w = 2 * np.pi * f
    lev = both(load_preset("levelled"), auxiliary_volume_m3=0.02)
    fig, axes = plt.subplots(2, 1, figsize=(7.5, 6.5), sharex=True)
    for g in (1e-8, 1e-7, 1e-6):
        s = static_state(both(lev, orifice_conductance_m3_per_s_pa=g), 16_100.0)
        k = s.dynamic_stiffness(f)[:, 0]
        axes[0].semilogx(f, 1e-3 * k.real, label=f"G = {g:g} m³/(s Pa)")
        axes[1].loglog(f, k.imag / w, label=f"G = {g:g} m³/(s Pa)")
    s = static_state(lev, 16_100.0)
    for val, lab in ((1e-3 * s.stiffness_n_per_m[0], "rigid (G → ∞)"),
                     (1e-3 * s.chamber_stiffness_n_per_m[0], "chamber alone (G = 0)")):
        axes[0].axhline(val, color="0.4", ls="--", lw=0.8)
        axes[0].text(f[0], val, " " + lab, va="bottom", fontsize=8, color="0.3")
    axes[0].set_ylabel("storage stiffness Re K (kN/m)")
    axes[1].set_ylabel("equivalent damping Im K / ω (N s/m)")
    axes[1].axhline(11_085.0, color="0.4", ls=":", lw=0.8)
    axes[1].text(f[0], 11_085.0, " Table 1 damper", va="bottom", fontsize=8, color="0.3")
    axes[1].set_ylim(1e1, 1e6)
    axes[1].set_xlabel("frequency (Hz)")
    axes[0].set_title("Orifice-connected 20 L reservoir, levelled at 0.28 m, 16,100 kg (FL)")
    for a in axes:
        a.grid(alpha=0.3, which="both")
        a.legend(fontsize=8)
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    path = out / "orifice_dynamic_stiffness.png"
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
    return path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(Path(__file__).parent))
    args = ap.parse_args()
    print(table())
    print(plot(Path(args.out)))


if __name__ == "__main__":
    main()
