"""``busuq simulate``: one bus, one road; maxima and RMS of the responses, CSV and plot."""

from __future__ import annotations

import argparse

from busuq.commands._common import (
    add_params_arguments,
    add_road_arguments,
    check_writable,
    emit_json,
    params_from_args,
    positive,
    road_from_args,
)
from busuq.commands.model import static_summary


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("simulate", help="simulate one bus over a road", description=__doc__)
    p.add_argument("--mass-kg", type=float, required=True,
                   help="sprung mass, kg (5,000-40,000)")
    p.add_argument("--duration-s", type=float, default=5.0, help="simulated time, s (default 5)")
    p.add_argument("--seed", type=int, default=0, help="seed of a random road (default 0)")
    add_road_arguments(p)
    add_params_arguments(p)
    p.add_argument("--out", default=None, help="write all channels to this CSV file")
    p.add_argument("--plot", default=None, help="write a PNG plot of the responses")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from busuq.envs.airspring import check_mass
    from busuq.envs.simulate import simulate

    params = params_from_args(args)
    check_mass(args.mass_kg)
    positive("--duration-s", args.duration_s, "s")
    road = road_from_args(args, params)
    out = check_writable(args.out, "--out") if args.out else None
    plot = check_writable(args.plot, "--plot") if args.plot else None
    res = simulate([args.mass_kg], road, args.duration_s, params=params)
    summary = res.summary(0)
    static, limits = static_summary(params, args.mass_kg)
    report = {"mass_kg": float(args.mass_kg), "duration_s": res.meta["duration_s"],
              "timestep_s": res.meta["timestep_s"], "road": res.meta["road"], **summary,
              "static": static, "limits": limits}
    if out:
        res.to_csv(out)
        report["csv"] = str(out)
    if plot:
        plot_result(res, plot)
        report["plot"] = str(plot)
    if args.json:
        emit_json(report)
        return 0
    print(f"mass {args.mass_kg:.0f} kg, {res.meta['duration_s']:.3f} s, road {road.describe()}")
    for axle, st in static.items():
        print(f"  {axle} spring ({st['spring_model']}): static height {st['height_m']:.4f} m, "
              f"gauge pressure {st['gauge_pressure_pa']:.4g} Pa")
    for f in limits:
        print(f"  LIMIT {f['message']}")
    for name in summary["max_abs"]:
        print(f"  {name:<16} max|.| {summary['max_abs'][name]:12.5g}   rms "
              f"{summary['rms'][name]:12.5g}")
    print(f"  W_k-weighted RMS CG acceleration {summary['wk_rms']['cg_accel_mps2']:.4g} m/s^2")
    return 0


def plot_result(res, path) -> None:
    """Four-panel PNG of one run (written atomically)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from busuq.envs.names import CORNERS
    from busuq.utils.atomic import atomic_path

    t = res.time_s
    fig, axes = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    axes[0].plot(t, res["cg_accel_mps2"][0], lw=1)
    axes[0].set_ylabel("CG accel. (m/s²)")
    for k, c in enumerate(CORNERS):
        axes[1].plot(t, 1e3 * res["deflection_m"][0][:, k], lw=1, label=c.upper())
        axes[2].plot(t, 1e-3 * res["wheel_load_n"][0][:, k], lw=1, label=c.upper())
        axes[3].plot(t, 1e3 * res["road_m"][0][:, k], lw=1, label=c.upper())
    axes[1].set_ylabel("deflection (mm)")
    axes[2].set_ylabel("wheel load (kN)")
    axes[3].set_ylabel("road (mm)")
    axes[3].set_xlabel("time (s)")
    axes[1].legend(ncol=4, fontsize=8)
    axes[0].set_title(f"busuq simulate: m_s = {res.mass_kg[0]:.0f} kg")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    try:
        with atomic_path(path, suffix=".png") as tmp:
            fig.savefig(tmp, dpi=110)
    finally:
        plt.close(fig)
