"""Build the 7-DOF bus MJCF from :class:`~busuq.envs.params.BusParams`.

Structure (every element named, names in :mod:`busuq.envs.names`):

- ``sprung_body`` with three joints in series: ``heave`` (slide, +z up), ``roll`` (hinge about
  +x, positive lifts the left side) and ``pitch`` (hinge about -y, positive lifts the front).
  Its CG lies on both hinge axes, so gravity exerts no moment.
- four ``wheel_*`` bodies, each on a vertical slide joint to the world (the paper's four
  unsprung DOF). Joint positions are zero at static equilibrium.
- four fixed tendons ``deflection_*``: length = z_s +- B/2 theta_x +- l theta_y - z_t, exactly
  the linear corner kinematics of Eq. 8, i.e. the spring extension d (positive = extension).
- per corner three actuators: ``air_spring_*``, the spring and the damper in one (bias: the
  polytropic force, biastype user, evaluated by the C callback at every physics step from
  ``biasprm``; gain: affine ``-d'(t)``, so the damper force is ``-c d'`` with ctrl = c in
  N s/m), ``active_*`` (force = ctrl, N) and ``tyre_*`` on the wheel joint: an integrator
  actuator whose activation is the road height q and whose ctrl is the road velocity, force
  ``F_t0 + k_t (q - z_t)``. The road is then exactly piecewise linear between control
  updates, at native speed. (One actuator for spring and damper rather than two: MuJoCo's
  actuation cost grows with the actuator count; the force is the same sum.)
- with an orifice-connected reservoir on either axle, per corner one more actuator
  ``reservoir_*`` on the same tendon, after all others: ``dyntype="user"`` (the C
  callback advances the reservoir's gas density, activation 0 at rest), no force; the
  spring's callback reads that activation. Without one the model is exactly the above.
- contacts disabled: the tyre is a bilateral spring, never a contact (the road is not a body).
- optional (the env's models, :class:`ActuatorLag`): the controlled actuators (the
  ``air_spring_*`` dampers or the ``active_*`` forces) get ``dyntype="user"`` with the lag
  tag: their activation is the applied damping coefficient / force, a first-order lag of
  the command (ctrl), clamped to the actuator's range (``actrange``).
- optional (``wk_filter=True``, the env's models): one more actuator ``wk_filter`` on the
  heave joint, last, with no force and 9 activations carrying the ISO 2631-1 W_k filter of
  the body's vertical acceleration at the physics step (its discretisation in the custom
  numeric ``wk_filter_zoh``; the C callback advances it, see ``envs/_airspring.c``).

Gravity is on; the static preloads (``F_0`` in the springs, ``F_t0`` in the tyres) balance it,
so ``qpos = 0`` is the exact equilibrium for the mass the model was last set to.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from busuq.envs import names as N
from busuq.envs.airspring import static_state
from busuq.envs.iso2631 import wk_zoh
from busuq.envs.params import BusParams

#: ``biasprm`` layout of the ``air_spring_*`` actuators, shared with ``_airspring.c``.
BIAS_TAG = 7301.0
"""biasprm[0]: marks an actuator as a busuq polytropic spring (the callback checks it)."""
RESERVOIR_TAG = 7302.0
"""biasprm[0] of a ``reservoir_*`` actuator (same layout; the dynamics callback checks it)."""
BIAS_AREA, BIAS_PM0, BIAS_HM0, BIAS_LAMBDA, BIAS_PATM, BIAS_CORNER = 1, 2, 3, 4, 5, 6
BIAS_OFFSET, BIAS_CONDUCTANCE, BIAS_RESERVOIR_ACT = 7, 8, 9
"""e = V_aux / A (m), G (m^3/(s Pa)), 1 + activation address of the reservoir (0: none)."""

#: ``dynprm[0]`` of a lagged actuator and of the W_k filter (the dynamics callback checks it).
LAG_TAG = 7304.0
WK_TAG = 7303.0

#: Spring models :func:`build_xml` can emit.
SPRING_MODELS = ("polytropic", "linear")
#: Which actuators an :class:`ActuatorLag` acts on.
LAG_KINDS = ("damper", "active")


@dataclass(frozen=True)
class ActuatorLag:
    """A first-order lag (and optional rate limit) between the controls and the actuators.

    Attributes:
        kind: ``"damper"`` (the ``air_spring_*`` damping coefficients, N s/m) or
            ``"active"`` (the ``active_*`` forces, N).
        time_constant_s: tau, s (0: the applied value jumps to the command each step,
            within the rate limit).
        max_rate_per_s: limit of |du/dt| (N s/m per s or N/s); None: none.
        value_range: ``(lo, hi)`` the applied value is clamped to (``actrange``).
        rest: the applied value at rest (4 corners), inside ``value_range``.
    """

    kind: str
    time_constant_s: float
    max_rate_per_s: float | None
    value_range: tuple[float, float]
    rest: tuple[float, float, float, float]

    def __post_init__(self) -> None:
        if self.kind not in LAG_KINDS:
            raise ValueError(f"kind={self.kind!r} is not one of {LAG_KINDS}")
        lo, hi = self.value_range
        if not (lo <= hi and all(lo <= r <= hi for r in self.rest)):
            raise ValueError(f"rest={self.rest!r} must lie in value_range={self.value_range!r}")

    def dynprm(self) -> str:
        return f"{_f(LAG_TAG)} {_f(self.time_constant_s)} {_f(self.max_rate_per_s or 0.0)}"

    def actrange(self) -> str:
        """The activation's clamp, and ``actearly``: the force of a physics step uses the
        lagged value at its end (so a lag of 0 is no lag, not one physics step of delay)."""
        lo, hi = self.value_range
        return f'actlimited="true" actrange="{_f(lo)} {_f(hi)}" actearly="true"'


def _f(x: float) -> str:
    return repr(float(x))


def body_inertia(params: BusParams, mass_kg: float) -> np.ndarray:
    """Diagonal inertia of the sprung body, kg m^2: I_x = m r_x^2, I_y = I_z = m r_y^2."""
    ix = mass_kg * params.body.roll_gyration_radius_m**2
    iy = mass_kg * params.body.pitch_gyration_radius_m**2
    return np.array([ix, iy, iy])


def corner_geometry(params: BusParams) -> tuple[np.ndarray, np.ndarray]:
    """(x, y) of the four suspension points relative to the CG, m, order FL, FR, RL, RR."""
    lf, lr = params.front.cg_distance_m, params.rear.cg_distance_m
    bf, br = params.front.track_width_m / 2, params.rear.track_width_m / 2
    return np.array([lf, lf, -lr, -lr]), np.array([bf, -bf, br, -br])


def has_reservoir(params: BusParams) -> bool:
    """True if either axle's auxiliary volume sits behind an orifice: the model then has
    four ``reservoir_*`` actuators (one activation each)."""
    return params.front.air_spring.has_reservoir or params.rear.air_spring.has_reservoir


def spring_biasprm(params: BusParams, mass_kg: ArrayLike,
                   reservoir_act: ArrayLike | None = None) -> np.ndarray:
    """biasprm rows ``(..., 4, 10)`` of the polytropic springs for sprung mass(es).

    Args:
        reservoir_act: activation addresses ``(4,)`` of the ``reservoir_*`` actuators in a
            model that has them (stored as 1 + address; corners without an orifice get 0);
            None: no reservoirs.
    """
    s = static_state(params, mass_kg)
    prm = np.zeros(s.load_n.shape + (10,))
    prm[..., 0] = BIAS_TAG
    prm[..., BIAS_AREA] = s.area_m2
    prm[..., BIAS_PM0] = s.pressure_pa
    prm[..., BIAS_HM0] = s.height_m
    prm[..., BIAS_LAMBDA] = s.polytropic_index
    prm[..., BIAS_PATM] = s.atmospheric_pressure_pa
    prm[..., BIAS_CORNER] = np.arange(4)
    prm[..., BIAS_OFFSET] = s.gas_offset_m
    res = s.has_reservoir
    prm[..., BIAS_CONDUCTANCE] = np.where(res, s.conductance_m3_per_s_pa, 0.0)
    if reservoir_act is not None:
        prm[..., BIAS_RESERVOIR_ACT] = np.where(res, 1.0 + np.asarray(reservoir_act, float), 0.0)
    return prm


def reservoir_biasprm(params: BusParams, mass_kg: ArrayLike) -> np.ndarray:
    """biasprm rows ``(..., 4, 10)`` of the ``reservoir_*`` actuators: the springs' layout
    with :data:`RESERVOIR_TAG` (a corner without an orifice gets tag 0: no dynamics)."""
    prm = spring_biasprm(params, mass_kg)
    res = static_state(params, mass_kg).has_reservoir
    prm[..., 0] = np.where(res, RESERVOIR_TAG, 0.0)
    return prm


def linear_spring_biasprm(params: BusParams, mass_kg: ArrayLike) -> np.ndarray:
    """biasprm rows ``(..., 4, 10)`` of linear springs (F_0 - k d) with the same static state."""
    s = static_state(params, mass_kg)
    prm = np.zeros(s.load_n.shape + (10,))
    prm[..., 0] = s.load_n
    prm[..., 1] = -s.stiffness_n_per_m
    return prm


def tyre_preload(params: BusParams, mass_kg: ArrayLike) -> np.ndarray:
    """Static tyre forces F_t0 = F_0 + m_t g per wheel, N, shape ``(..., 4)``."""
    s = static_state(params, mass_kg)
    mt = np.array([params.front.unsprung_mass_kg] * 2 + [params.rear.unsprung_mass_kg] * 2)
    return s.load_n + mt * params.gravity_mps2


def build_xml(params: BusParams | None = None, *, spring_model: str = "polytropic",
              visual: bool = True, lag: ActuatorLag | None = None,
              wk_filter: bool = False) -> str:
    """Return the MJCF text of the bus for ``params`` at its ``body.sprung_mass_kg``.

    Args:
        params: bus parameters (default: Table 1).
        spring_model: ``"polytropic"`` (the paper's nonlinear spring, via the C callback) or
            ``"linear"`` (a linear spring with the same static load and stiffness: the
            benchmark's baseline, no callback).
        visual: include what only rendering uses (light, camera, ground, body and wheel
            geoms, mount and hub sites, materials). ``False`` gives the physics alone: the
            same bodies, joints, tendons and actuators with the same ids, the same
            dynamics bit for bit, and a cheaper ``mj_step`` (no geom, site or camera
            poses to compute); it cannot be rendered.
        lag: a lag of the damper or active actuators (:class:`ActuatorLag`); None: the
            controls act at once.
        wk_filter: add the ``wk_filter`` actuator (the W_k comfort filter at the physics
            step, for :func:`wk_zoh` at ``params.sim.timestep_s``).

    Raises:
        ValueError: unknown ``spring_model``.
    """
    p = params or BusParams()
    if spring_model not in SPRING_MODELS:
        raise ValueError(f"spring_model={spring_model!r} is not one of {SPRING_MODELS}")
    m = p.body.sprung_mass_kg
    inertia = body_inertia(p, m)
    xs, ys = corner_geometry(p)
    axles = [p.front, p.front, p.rear, p.rear]
    r_w = [a.tyre.rolling_radius_m for a in axles]
    h_cg = p.body.cg_height_m
    reservoir = spring_model == "polytropic" and has_reservoir(p)
    damper_lag = lag if lag is not None and lag.kind == "damper" else None
    active_lag = lag if lag is not None and lag.kind == "active" else None
    # activations in actuator order: lagged dampers, lagged active forces, the tyres
    # (integrators), the reservoirs, the W_k filter
    res_act0 = 4 * (damper_lag is not None) + 4 * (active_lag is not None) + 4
    bias = (spring_biasprm(p, m, np.arange(4) + res_act0 if reservoir else None)
            if spring_model == "polytropic" else linear_spring_biasprm(p, m))
    ft0 = tyre_preload(p, m)
    b = p.body
    lines = [
        f'<mujoco model="{N.MODEL}">',
        '  <compiler angle="radian" autolimits="true"/>',
        f'  <option timestep="{_f(p.sim.timestep_s)}" integrator="{p.sim.integrator}"'
        f' gravity="0 0 {_f(-p.gravity_mps2)}">',
        '    <flag contact="disable"/>',
        "  </option>",
        '  <size nuserdata="4"/>',
    ]

    def vis(*text: str) -> list[str]:
        return list(text) if visual else []

    lines += vis(
        '  <visual><global offwidth="960" offheight="540"/></visual>',
        "  <asset>",
        '    <texture name="grid" type="2d" builtin="checker" width="512" height="512"'
        ' rgb1="0.32 0.34 0.36" rgb2="0.27 0.29 0.31"/>',
        '    <material name="road" texture="grid" texrepeat="8 8" reflectance="0.05"/>',
        '    <material name="paint" rgba="0.85 0.45 0.12 0.55"/>',
        '    <material name="rubber" rgba="0.08 0.08 0.08 1"/>',
        "  </asset>")
    lines.append("  <worldbody>")
    lines += vis(
        f'    <light name="{N.LIGHT}" pos="0 -6 12" dir="0 0.4 -1" directional="true"/>',
        f'    <geom name="{N.GROUND_GEOM}" type="plane" size="40 10 0.1" material="road"'
        ' contype="0" conaffinity="0"/>',
        f'    <camera name="{N.TRACKING_CAMERA}" pos="2 -16 3.5" xyaxes="1 0 0 0 0.25 1"'
        ' mode="fixed"/>')
    lines += [
        f'    <body name="{N.SPRUNG_BODY}" pos="0 0 {_f(h_cg)}">',
        f'      <joint name="{N.HEAVE_JOINT}" type="slide" axis="0 0 1"/>',
        f'      <joint name="{N.ROLL_JOINT}" type="hinge" axis="1 0 0"/>',
        f'      <joint name="{N.PITCH_JOINT}" type="hinge" axis="0 -1 0"/>',
        f'      <inertial pos="0 0 0" mass="{_f(m)}" diaginertia="{" ".join(map(_f, inertia))}"/>',
    ]
    lines += vis(
        f'      <geom name="{N.BODY_GEOM}" type="box" material="paint" contype="0"'
        f' conaffinity="0" mass="0" pos="0 0 {_f(b.height_m / 2 - 0.4)}"'
        f' size="{_f(b.length_m / 2)} {_f(b.width_m / 2)} {_f(b.height_m / 2)}"/>')
    for i, c in enumerate(N.CORNERS):
        z_mount = r_w[i] - h_cg + 0.35
        lines += vis(
            f'      <site name="{N.body_corner_site(c)}" pos="{_f(xs[i])} {_f(ys[i])}'
            f' {_f(z_mount)}" size="0.06"/>'
        )
    lines.append("    </body>")
    for i, c in enumerate(N.CORNERS):
        a = axles[i]
        lines += [
            f'    <body name="{N.wheel_body(c)}" pos="{_f(xs[i])} {_f(ys[i])} {_f(r_w[i])}">',
            f'      <joint name="{N.wheel_joint(c)}" type="slide" axis="0 0 1"/>',
            f'      <inertial pos="0 0 0" mass="{_f(a.unsprung_mass_kg)}"'
            ' diaginertia="40 60 40"/>',
        ]
        lines += vis(
            f'      <geom name="{N.wheel_geom(c)}" type="cylinder" material="rubber"'
            f' contype="0" conaffinity="0" mass="0" size="{_f(r_w[i])} 0.15"'
            ' euler="1.5707963267948966 0 0"/>',
            f'      <site name="{N.wheel_site(c)}" pos="0 0 0" size="0.05"/>')
        lines.append("    </body>")
    lines += ["  </worldbody>", "  <tendon>"]
    for i, c in enumerate(N.CORNERS):
        lines += [
            f'    <fixed name="{N.deflection_tendon(c)}">',
            f'      <joint joint="{N.HEAVE_JOINT}" coef="1"/>',
            f'      <joint joint="{N.ROLL_JOINT}" coef="{_f(ys[i])}"/>',
            f'      <joint joint="{N.PITCH_JOINT}" coef="{_f(xs[i])}"/>',
            f'      <joint joint="{N.wheel_joint(c)}" coef="-1"/>',
            "    </fixed>",
        ]
    lines += ["  </tendon>"]
    if wk_filter:
        phi, gamma, _ = wk_zoh(p.sim.timestep_s)
        data = " ".join(_f(v) for v in np.concatenate([phi.ravel(), gamma]))
        lines += ["  <custom>",
                  f'    <numeric name="{N.WK_FILTER_NUMERIC}" size="{phi.size + gamma.size}"'
                  f' data="{data}"/>',
                  "  </custom>"]
    lines += ["  <actuator>"]
    d_dyn = (f' dyntype="user" dynprm="{damper_lag.dynprm()}" {damper_lag.actrange()}'
             if damper_lag is not None else "")
    for i, c in enumerate(N.CORNERS):
        prm = " ".join(_f(v) for v in bias[i])
        kind = "user" if spring_model == "polytropic" else "affine"
        lines.append(
            f'    <general name="{N.spring_actuator(c)}" tendon="{N.deflection_tendon(c)}"'
            f' gaintype="affine" gainprm="0 0 -1" biastype="{kind}" biasprm="{prm}"{d_dyn}/>'
        )
    for c in N.CORNERS:
        if active_lag is None:
            lines.append(
                f'    <motor name="{N.active_actuator(c)}" tendon="{N.deflection_tendon(c)}"'
                ' gear="1"/>'
            )
        else:
            lines.append(
                f'    <general name="{N.active_actuator(c)}" tendon="{N.deflection_tendon(c)}"'
                f' gaintype="fixed" gainprm="1" biastype="none" dyntype="user"'
                f' dynprm="{active_lag.dynprm()}" {active_lag.actrange()}/>'
            )
    for i, c in enumerate(N.CORNERS):
        kt = axles[i].tyre.stiffness_n_per_m
        lines.append(
            f'    <general name="{N.tyre_actuator(c)}" joint="{N.wheel_joint(c)}"'
            f' dyntype="integrator" gaintype="fixed" gainprm="{_f(kt)}"'
            f' biastype="affine" biasprm="{_f(ft0[i])} {_f(-kt)} 0"/>'
        )
    if reservoir:
        rprm = reservoir_biasprm(p, m)
        for i, c in enumerate(N.CORNERS):
            prm = " ".join(_f(v) for v in rprm[i])
            lines.append(
                f'    <general name="{N.reservoir_actuator(c)}" tendon="{N.deflection_tendon(c)}"'
                f' dyntype="user" gaintype="fixed" gainprm="0" biastype="none"'
                f' biasprm="{prm}"/>'
            )
    if wk_filter:
        # numeric 0 (the only one); dof 0 (the heave joint is the first); checked by
        # busuq.envs.model.ModelIndex
        lines.append(
            f'    <general name="{N.WK_FILTER_ACTUATOR}" joint="{N.HEAVE_JOINT}" dyntype="user"'
            f' actdim="9" dynprm="{_f(WK_TAG)} 0 0" gaintype="fixed" gainprm="0"'
            ' biastype="none"/>'
        )
    lines += ["  </actuator>", "</mujoco>", ""]
    return "\n".join(lines)
