"""Bus parameters: one frozen dataclass tree, SI units, sources per field.

Defaults are the paper's Table 1 (Li, Jing & Ni 2023) unless marked *assumed*. Derived
quantities (static load, pressure, height, linear stiffness) are pure functions in
:mod:`busuq.envs.airspring`, never stored here.

Presets are TOML files (``assets/presets/*.toml``) read with :func:`load_preset`; unknown keys
are an error. :func:`with_overrides` applies dotted-path overrides such as
``{"front.tyre.stiffness_n_per_m": 7e5}``.

Example:
    >>> p = BusParams()
    >>> p.body.sprung_mass_kg
    12200.0
    >>> p2 = with_overrides(p, {"body.sprung_mass_kg": 15000})
    >>> p2.body.sprung_mass_kg, p.body.sprung_mass_kg
    (15000.0, 12200.0)
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import Field, dataclass, field, fields, is_dataclass, replace
from pathlib import Path
from typing import Any

from busuq.utils.validation import MASS_RANGE_KG as _MASS_RANGE_KG
from busuq.utils.validation import check_number

#: Allowed sprung-mass range for the model, kg (the CLI and the env enforce it): the one
#: :data:`busuq.utils.validation.MASS_RANGE_KG` every package shares.
MASS_RANGE_KG: tuple[float, float] = _MASS_RANGE_KG


@dataclass(frozen=True)
class AirSpringParams:
    """Polytropic air spring (one corner): the paper's closed chamber (Eqs. 1-3) and beyond.

    Three gas models share these fields (equations in :mod:`busuq.envs.airspring`):

    - **closed chamber** (default): a fixed gas mass in the volume ``A h`` plus an optional
      rigidly connected ``auxiliary_volume_m3``; the static height follows from the free
      state ``(p_0, h_0)`` and sags with the load.
    - **levelled** (``levelling=True``): a levelling valve sets the gas mass at each load so
      that the static height is ``ride_height_m``. The valve is quasi-static: slow against
      the vibration, so during a run the gas mass is fixed at the levelled value;
      ``free_pressure_pa`` / ``free_height_m`` then play no role.
    - **orifice-connected reservoir** (``orifice_conductance_m3_per_s_pa`` set): the
      auxiliary volume sits behind a pipe or orifice with laminar (compressible
      Hagen-Poiseuille) flow, which makes stiffness and damping depend on frequency. The
      statics are those of the rigid connection (the pressures equalise at rest).
    """

    free_pressure_pa: float = 7.75e5
    """p_0: absolute pressure at the free height h_0, Pa (Table 1)."""
    free_height_m: float = 0.3
    """h_0: height of the spring at which the pressure is p_0, m (Table 1)."""
    effective_area_m2: float = 0.042
    """A: effective area, m^2 (Table 1); chamber volume V = h A (Eq. 3)."""
    polytropic_index: float = 1.3
    """lambda: polytropic exponent of p V^lambda = const, dimensionless (Table 1)."""
    atmospheric_pressure_pa: float = 101_000.0
    """p_atm: ambient absolute pressure, Pa (Table 1)."""
    auxiliary_volume_m3: float = 0.0
    """V_aux: gas volume connected to the chamber (piston volume or reservoir), m^3
    (default 0: the paper's chamber alone). Rigidly connected unless
    ``orifice_conductance_m3_per_s_pa`` is set."""
    orifice_conductance_m3_per_s_pa: float | None = None
    """G: laminar volumetric conductance of the pipe/orifice between chamber and auxiliary
    volume, m^3/(s Pa): volume flow = G (p_chamber - p_aux); for a pipe of diameter D and
    length L, G = pi D^4 / (128 mu L) (Hagen-Poiseuille). None (default): a rigid
    connection (the limit G -> inf); 0: the auxiliary volume is closed off. Needs
    ``auxiliary_volume_m3 > 0``."""
    levelling: bool = False
    """Levelling valve (quasi-static): the gas mass is set at each load so that the static
    height is ``ride_height_m``. Default False: the paper's fixed gas mass."""
    ride_height_m: float | None = None
    """Static height the levelling valve holds, m; required when ``levelling`` is on, and
    only then."""
    max_gauge_pressure_pa: float = 1.2e6
    """Highest allowed static gauge pressure p_m0 - p_atm, Pa (assumed: a typical rating of
    city-bus air springs). ``busuq model`` flags a load that exceeds it."""
    bump_stop_height_m: float = 0.12
    """Spring height at which the bump stop engages, m (assumed): the lower end of the
    spring's travel."""
    rebound_height_m: float = 0.45
    """Largest spring height (rebound stop), m (assumed): the upper end of the travel."""

    def __post_init__(self) -> None:
        check_number("free_pressure_pa", self.free_pressure_pa, "Pa", 0.0, 1e8, lo_open=True)
        check_number("free_height_m", self.free_height_m, "m", 0.0, 5.0, lo_open=True)
        check_number("effective_area_m2", self.effective_area_m2, "m^2", 0.0, 10.0, lo_open=True)
        check_number("polytropic_index", self.polytropic_index, "", 1.0, 1.67)
        check_number("atmospheric_pressure_pa", self.atmospheric_pressure_pa, "Pa", 0.0, 2e5)
        check_number("auxiliary_volume_m3", self.auxiliary_volume_m3, "m^3", 0.0, 10.0)
        if self.orifice_conductance_m3_per_s_pa is not None:
            check_number("orifice_conductance_m3_per_s_pa",
                         self.orifice_conductance_m3_per_s_pa, "m^3/(s Pa)", 0.0, 1e3)
            if self.auxiliary_volume_m3 == 0.0:
                raise ValueError(
                    f"orifice_conductance_m3_per_s_pa={self.orifice_conductance_m3_per_s_pa!r}"
                    " m^3/(s Pa) needs an auxiliary volume: auxiliary_volume_m3=0.0 m^3 must "
                    "be in (0, 10] m^3 (or leave the conductance unset for no reservoir)")
        if not isinstance(self.levelling, bool):
            raise ValueError(f"levelling={self.levelling!r} must be true or false")
        if self.levelling:
            if self.ride_height_m is None:
                raise ValueError("ride_height_m is required when levelling=True: a levelled "
                                 "spring needs the height its valve holds, in (0, 5] m")
            check_number("ride_height_m", self.ride_height_m, "m", 0.0, 5.0, lo_open=True)
        elif self.ride_height_m is not None:
            raise ValueError(f"ride_height_m={self.ride_height_m!r} m is only used by a "
                             "levelled spring: set levelling=true, or leave ride_height_m "
                             "unset")
        check_number("max_gauge_pressure_pa", self.max_gauge_pressure_pa, "Pa", 0.0, 1e8,
                     lo_open=True)
        check_number("bump_stop_height_m", self.bump_stop_height_m, "m", 0.0, 5.0)
        check_number("rebound_height_m", self.rebound_height_m, "m", self.bump_stop_height_m,
                     5.0, lo_open=True)

    @property
    def model(self) -> str:
        """The gas model in use: ``"closed"``, ``"levelled"``, each with ``"+aux"`` (rigid
        auxiliary volume) or ``"+orifice"`` (reservoir behind an orifice)."""
        base = "levelled" if self.levelling else "closed"
        if self.auxiliary_volume_m3 == 0.0:
            return base
        return base + ("+aux" if self.orifice_conductance_m3_per_s_pa is None else "+orifice")

    @property
    def has_reservoir(self) -> bool:
        """True if the auxiliary volume is behind an orifice (one extra state per corner)."""
        return self.orifice_conductance_m3_per_s_pa is not None


@dataclass(frozen=True)
class DamperParams:
    """Linear viscous damper in parallel with the air spring (one corner)."""

    damping_n_s_per_m: float = 11_085.0
    """c: damping coefficient, N s/m (Table 1). Force on the body -c d(d)/dt (restoring)."""

    def __post_init__(self) -> None:
        check_number("damping_n_s_per_m", self.damping_n_s_per_m, "N s/m", 0.0, 1e7)


@dataclass(frozen=True)
class TyreParams:
    """Tyre as a bilateral linear spring, always in contact (one wheel)."""

    stiffness_n_per_m: float = 650_000.0
    """k_t: vertical tyre stiffness, N/m (Table 1). Force on the wheel k_t (q - z_t)."""
    rolling_radius_m: float = 0.478
    """Wheel radius, m; geometry for drawing only (assumed: the estimation spec's r_w)."""

    def __post_init__(self) -> None:
        check_number("stiffness_n_per_m", self.stiffness_n_per_m, "N/m", 0.0, 1e9, lo_open=True)
        check_number("rolling_radius_m", self.rolling_radius_m, "m", 0.0, 2.0, lo_open=True)


@dataclass(frozen=True)
class AxleParams:
    """One axle: geometry, unsprung masses and the suspension parts of both corners."""

    cg_distance_m: float = 4.425
    """l_f or l_r: horizontal distance from the sprung-mass CG to the axle, m (Table 1)."""
    track_width_m: float = 1.744
    """B_f or B_r: lateral distance between the left and right suspension points, m (Table 1)."""
    unsprung_mass_kg: float = 435.0
    """m_t: unsprung mass of each wheel of this axle, kg (Table 1)."""
    air_spring: AirSpringParams = field(default_factory=AirSpringParams)
    damper: DamperParams = field(default_factory=DamperParams)
    tyre: TyreParams = field(default_factory=TyreParams)

    def __post_init__(self) -> None:
        check_number("cg_distance_m", self.cg_distance_m, "m", 0.0, 20.0, lo_open=True)
        check_number("track_width_m", self.track_width_m, "m", 0.0, 5.0, lo_open=True)
        check_number("unsprung_mass_kg", self.unsprung_mass_kg, "kg", 0.0, 1e4, lo_open=True)


@dataclass(frozen=True)
class BodyParams:
    """The sprung body (3 DOF: heave, roll, pitch)."""

    sprung_mass_kg: float = 12_200.0
    """m_s: sprung mass, kg (Table 1: the empty bus). Varied per run/episode."""
    empty_mass_kg: float = 12_200.0
    """Mass of the empty bus, kg: the lower end of its physical range (paper Sec. 2.3.2,
    "according to the passenger capacity ... from 12,200 kg to 20,000 kg")."""
    laden_mass_kg: float = 20_000.0
    """Mass of the fully laden bus, kg: the upper end of its physical range (paper
    Sec. 2.3.2). Fleet distributions are truncated to ``[empty_mass_kg, laden_mass_kg]``
    where a study needs buses that can exist (the env, the design study)."""
    roll_gyration_radius_m: float = 0.9
    """r_x with I_x = m_s r_x^2, m (assumed: the paper gives no inertias)."""
    pitch_gyration_radius_m: float = 3.0
    """r_y with I_y = m_s r_y^2, m (assumed: the paper gives no inertias)."""
    cg_height_m: float = 1.1
    """Height of the sprung CG above the road at equilibrium, m; drawing only (assumed)."""
    length_m: float = 12.0
    """Body length, m; drawing only (assumed: a 12 m city bus)."""
    width_m: float = 2.55
    """Body width, m; drawing only (assumed)."""
    height_m: float = 2.9
    """Body height, m; drawing only (assumed)."""

    def __post_init__(self) -> None:
        check_number("sprung_mass_kg", self.sprung_mass_kg, "kg", *MASS_RANGE_KG)
        check_number("empty_mass_kg", self.empty_mass_kg, "kg", *MASS_RANGE_KG)
        check_number("laden_mass_kg", self.laden_mass_kg, "kg", self.empty_mass_kg,
                     MASS_RANGE_KG[1], lo_open=True)
        check_number("roll_gyration_radius_m", self.roll_gyration_radius_m, "m", 0.0, 10.0,
                     lo_open=True)
        check_number("pitch_gyration_radius_m", self.pitch_gyration_radius_m, "m", 0.0, 20.0,
                     lo_open=True)


@dataclass(frozen=True)
class SimulationParams:
    """Numerical settings of the MuJoCo model."""

    timestep_s: float = 0.001
    """Physics step, s (1 ms: sine maxima within 0.2 % of an adaptive ODE solution)."""
    integrator: str = "Euler"
    """MuJoCo integrator: ``"Euler"`` (semi-implicit, default) or ``"RK4"``."""

    def __post_init__(self) -> None:
        check_number("timestep_s", self.timestep_s, "s", 0.0, 0.01, lo_open=True)
        if self.integrator not in ("Euler", "RK4"):
            raise ValueError(
                f"integrator={self.integrator!r} is not one of 'Euler', 'RK4'"
            )


def _front() -> AxleParams:
    return AxleParams(cg_distance_m=4.425, track_width_m=1.744)


def _rear() -> AxleParams:
    return AxleParams(cg_distance_m=4.425, track_width_m=1.529)


@dataclass(frozen=True)
class BusParams:
    """All parameters of the 7-DOF city bus (defaults: the paper's Table 1)."""

    body: BodyParams = field(default_factory=BodyParams)
    front: AxleParams = field(default_factory=_front)
    rear: AxleParams = field(default_factory=_rear)
    gravity_mps2: float = 9.81
    """g, m/s^2."""
    sim: SimulationParams = field(default_factory=SimulationParams)

    def __post_init__(self) -> None:
        check_number("gravity_mps2", self.gravity_mps2, "m/s^2", 0.0, 30.0, lo_open=True)

    @property
    def mass_range_kg(self) -> tuple[float, float]:
        """The bus's physical mass range ``(empty_mass_kg, laden_mass_kg)``, kg."""
        return (self.body.empty_mass_kg, self.body.laden_mass_kg)

    @property
    def wheelbase_m(self) -> float:
        """l_f + l_r, m."""
        return self.front.cg_distance_m + self.rear.cg_distance_m

    def with_mass(self, mass_kg: float) -> BusParams:
        """Return a copy with another sprung mass (validated)."""
        return replace(self, body=replace(self.body, sprung_mass_kg=float(mass_kg)))

    def to_dict(self) -> dict[str, Any]:
        """Nested plain dict (JSON/TOML-able)."""
        return dataclasses.asdict(self)


def _optional(f: Field) -> bool:
    """The field may be None (declared ``X | None``)."""
    return "None" in str(f.type)


def _is_number(f: Field) -> bool:
    """The field holds a number: a float default, or an optional float (``float | None``)."""
    return isinstance(f.default, float) or (f.default is None and "float" in str(f.type))


def _coerce(cls: type, name: str, value: Any, where: str) -> Any:
    """A plain value for field ``name`` of ``cls``: float fields take numbers, bool fields
    true/false, optional fields also None / "none"; anything else raises ValueError."""
    f = {f.name: f for f in fields(cls)}[name]
    default = f.default
    optional = _optional(f)
    if isinstance(value, str) and value.strip().lower() in ("none", "null") and optional:
        return None
    if value is None and optional:
        return None
    if isinstance(default, bool):
        if isinstance(value, bool):
            return value
        text = str(value).strip().lower()
        if text in ("true", "1", "1.0", "yes", "on"):
            return True
        if text in ("false", "0", "0.0", "no", "off"):
            return False
        raise ValueError(f"parameter {where}{name}={value!r} must be true or false")
    if _is_number(f):
        if isinstance(value, bool) or not isinstance(value, (int, float, str)):
            raise ValueError(f"parameter {where}{name} has an invalid value {value!r}")
        try:
            return float(value)
        except ValueError:
            raise ValueError(f"parameter {where}{name}={value!r} is not a number") from None
    if isinstance(value, bool) or not isinstance(value, (int, float, str)):
        raise ValueError(f"parameter {where}{name} has an invalid value {value!r}")
    return value


def _from_mapping(cls: type, data: dict[str, Any], where: str) -> Any:
    """Build ``cls`` from a nested mapping; every level is validated once, with all its
    keys applied together (so dependent fields such as ``levelling`` and
    ``ride_height_m`` may come in any order)."""
    known = {f.name: f for f in fields(cls)}
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        if key not in known:
            raise ValueError(
                f"unknown parameter {where}{key!r}; known: {', '.join(sorted(known))}"
            )
        ftype = known[key].type
        sub = _DATACLASSES.get(ftype if isinstance(ftype, str) else getattr(ftype, "__name__", ""))
        if sub is not None:
            if not isinstance(value, dict):
                raise ValueError(f"parameter {where}{key} must be a table, got {value!r}")
            kwargs[key] = _from_mapping(sub, value, f"{where}{key}.")
        else:
            kwargs[key] = _coerce(cls, key, value, where)
    base = cls()
    return replace(base, **kwargs)


_DATACLASSES: dict[str, type] = {
    c.__name__: c
    for c in (AirSpringParams, DamperParams, TyreParams, AxleParams, BodyParams,
              SimulationParams)
}


def from_dict(data: dict[str, Any]) -> BusParams:
    """Build :class:`BusParams` from a nested dict; unknown keys raise ValueError."""
    return _from_mapping(BusParams, data, "")


def load_preset(path_or_name: str | Path) -> BusParams:
    """Load a TOML preset: a path, or a name of ``assets/presets/<name>.toml``.

    Raises:
        FileNotFoundError: no such file / preset.
        ValueError: an unknown key or an out-of-range value (names the key), invalid TOML,
            or a file that is not UTF-8 (names the file, line and byte).
    """
    p = Path(path_or_name)
    if not p.suffix:
        from busuq.assets import path as asset_path

        p = asset_path("presets", f"{path_or_name}.toml")
    from busuq.utils.textio import read_text

    try:
        data = tomllib.loads(read_text(p, line_word="line"))
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{p}: invalid TOML: {exc}") from exc
    try:
        return from_dict(data)
    except ValueError as exc:
        raise ValueError(f"{p}: {exc}") from exc


def with_overrides(params: BusParams, overrides: dict[str, Any]) -> BusParams:
    """Return a copy with dotted-path overrides, e.g. ``{"front.damper.damping_n_s_per_m": 9e3}``.

    All overrides are applied together and each parameter group is validated once, so the
    order does not matter (``levelling`` and ``ride_height_m`` may come in either order).
    Values may be numbers, ``true``/``false`` for switches and ``none`` for optional fields.

    Raises:
        ValueError: an unknown path (names it and the known fields) or an invalid value.
    """
    tree: dict[str, Any] = {}
    for dotted, value in overrides.items():
        parts = dotted.split(".")
        _check_path(params, parts, dotted)
        node = tree
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = value
    return _apply(params, tree, "")


def get_parameter(params: BusParams, dotted: str, *, group: bool = False) -> Any:
    """The value at a dotted parameter path, e.g. ``"front.damper.damping_n_s_per_m"``
    (with ``group``, the path may also end at a group, e.g. ``"front.air_spring"``).

    Raises:
        ValueError: an unknown path, or a group where ``group`` is false (as
            :func:`with_overrides`).
    """
    parts = dotted.split(".")
    _check_path(params, parts, dotted, group=group)
    obj: Any = params
    for name in parts:
        obj = getattr(obj, name)
    return obj


def is_number_parameter(params: BusParams, dotted: str) -> bool:
    """Whether the value at a dotted path is a number (possibly unset, ``float | None``)
    rather than a switch or a text.

    Raises:
        ValueError: an unknown path or a group.
    """
    *groups, name = dotted.split(".")
    _check_path(params, dotted.split("."), dotted)
    obj: Any = params
    for g in groups:
        obj = getattr(obj, g)
    return _is_number({f.name: f for f in fields(obj)}[name])


def _check_path(obj: Any, parts: list[str], dotted: str, *, group: bool = False) -> None:
    for i, name in enumerate(parts):
        names = [f.name for f in fields(obj)]
        if name not in names:
            raise ValueError(f"unknown parameter {dotted!r}: {name!r} not in {', '.join(names)}")
        current = getattr(obj, name)
        last = i == len(parts) - 1
        if last and is_dataclass(current) and not group:
            raise ValueError(f"parameter {dotted!r} is a group, not a value")
        if not last and not is_dataclass(current):
            raise ValueError(f"unknown parameter {dotted!r}: {name!r} is a value, not a group")
        obj = current


def _apply(obj: Any, tree: dict[str, Any], where: str) -> Any:
    kwargs: dict[str, Any] = {}
    for name, value in tree.items():
        if isinstance(value, dict) and is_dataclass(getattr(obj, name)):
            kwargs[name] = _apply(getattr(obj, name), value, f"{where}{name}.")
        else:
            kwargs[name] = _coerce(type(obj), name, value, where)
    return replace(obj, **kwargs)


def to_toml(params: BusParams) -> str:
    """The parameters as a TOML preset that :func:`load_preset` reads back identically.

    Unset optional fields (``None``) are left out. Floats are written with ``repr`` so that
    every value round-trips bit for bit.
    """
    lines: list[str] = []

    def value(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, float):
            return repr(v)
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        raise TypeError(f"cannot write {v!r} to TOML")

    def table(obj: Any, name: str) -> None:
        scalars = [(f.name, getattr(obj, f.name)) for f in fields(obj)
                   if not is_dataclass(getattr(obj, f.name))]
        scalars = [(k, v) for k, v in scalars if v is not None]
        if name and scalars:
            lines.append(f"\n[{name}]")
        lines.extend(f"{k} = {value(v)}" for k, v in scalars)
        for f in fields(obj):
            sub = getattr(obj, f.name)
            if is_dataclass(sub):
                table(sub, f"{name}.{f.name}" if name else f.name)

    table(params, "")
    return "\n".join(lines).lstrip("\n") + "\n"
