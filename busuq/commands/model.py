"""``busuq model``: static state and linear modes of the bus for one sprung mass."""

from __future__ import annotations

import argparse

from busuq.commands._common import add_params_arguments, emit_json, params_from_args


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("model", help="static spring state and vibration modes for a mass",
                       description=__doc__)
    p.add_argument("--mass-kg", type=float, required=True,
                   help="sprung mass, kg (5,000-40,000)")
    add_params_arguments(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def static_summary(params, mass_kg: float) -> tuple[dict, list[dict]]:
    """``(static, limits)`` of the ``--json`` output of ``busuq model`` and ``simulate``.

    ``static`` holds per axle the load, absolute and gauge pressure, height, gas volume,
    static stiffness and the spring model (``closed``, ``levelled``, ``+aux``,
    ``+orifice``); ``limits`` lists the static limits the load breaks (gauge pressure
    above ``max_gauge_pressure_pa``, a static height outside the spring's travel).
    """
    from busuq.envs.airspring import static_limit_violations, static_state

    s = static_state(params, mass_kg)
    static = {}
    for axle, k in (("front", 0), ("rear", 2)):
        spring = getattr(params, axle).air_spring
        static[axle] = {
            "height_m": float(s.height_m[k]),
            "pressure_pa": float(s.pressure_pa[k]),
            "gauge_pressure_pa": float(s.gauge_pressure_pa[k]),
            "volume_m3": float(s.volume_m3[k]),
            "stiffness_n_per_m": float(s.stiffness_n_per_m[k]),
            "load_n": float(s.load_n[k]),
            "spring_model": spring.model,
        }
    return static, static_limit_violations(params, mass_kg)


def describe(params, mass_kg: float) -> dict:
    """The ``busuq model --json`` object for ``mass_kg`` (see :func:`static_summary`)."""
    from busuq.envs.linear import modal_analysis

    static, limits = static_summary(params, mass_kg)
    modes = [m.to_dict() for m in modal_analysis(params, mass_kg)]
    return {"mass_kg": float(mass_kg), "static": static, "modes": modes, "limits": limits}


def run(args: argparse.Namespace) -> int:
    params = params_from_args(args)
    out = describe(params, args.mass_kg)
    if args.json:
        emit_json(out)
        return 0
    print(f"sprung mass {out['mass_kg']:.1f} kg")
    print(f"{'axle':<6} {'spring':<16} {'load N':>10} {'p abs Pa':>10} {'p gauge Pa':>11}"
          f" {'height m':>9} {'volume m3':>10} {'k N/m':>9}")
    for axle, s in out["static"].items():
        print(f"{axle:<6} {s['spring_model']:<16} {s['load_n']:>10.1f} {s['pressure_pa']:>10.0f}"
              f" {s['gauge_pressure_pa']:>11.0f} {s['height_m']:>9.4f} {s['volume_m3']:>10.5f}"
              f" {s['stiffness_n_per_m']:>9.0f}")
    for f in out["limits"]:
        print(f"LIMIT {f['message']}")
    print(f"\n{'mode':<18} {'f_d Hz':>8} {'f_n Hz':>8} {'f_u Hz':>8} {'zeta':>7}")
    for m in out["modes"]:
        print(f"{m['name']:<18} {m['frequency_hz']:>8.3f} {m['natural_frequency_hz']:>8.3f}"
              f" {m['undamped_frequency_hz']:>8.3f} {m['damping_ratio']:>7.3f}")
    print("f_d damped, f_n = |lambda|/2pi, f_u undamped (C = 0) eigenfrequency")
    return 0
