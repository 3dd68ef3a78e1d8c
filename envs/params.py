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
from dataclasses import dataclass, field, fields, is_dataclass, replace
from pathlib import Path
from typing import Any

from busuq.validation import check_number

#: Allowed sprung-mass range for the model, kg (the CLI and the env enforce it).
MASS_RANGE_KG: tuple[float, float] = (5_000.0, 40_000.0)


def _check_range(name: str, value: float, unit: str, lo: float, hi: float, *,
                 lo_open: bool = False) -> None:
    """Raise ValueError naming the field unless ``lo <(=) value <= hi`` and finite."""
    check_number(name, value, unit, lo, hi, lo_open=lo_open)


@dataclass(frozen=True)
class AirSpringParams:
    """Polytropic air spring, Eqs. (1)-(3) of the paper (one corner)."""

    free_pressure_pa: float = 7.75e5
    """p_0: absolute pressure at the free height h_0, Pa (Table 1)."""
    free_height_m: float = 0.3
    """h_0: height of the spring at which the pressure is p_0, m (Table 1)."""
    effective_area_m2: float = 0.042
    """A: effective area, m^2 (Table 1); volume V = h A (Eq. 3)."""
    polytropic_index: float = 1.3
    """lambda: polytropic exponent of p V^lambda = const, dimensionless (Table 1)."""
    atmospheric_pressure_pa: float = 101_000.0
    """p_atm: ambient absolute pressure, Pa (Table 1)."""

    def __post_init__(self) -> None:
        _check_range("free_pressure_pa", self.free_pressure_pa, "Pa", 0.0, 1e8, lo_open=True)
        _check_range("free_height_m", self.free_height_m, "m", 0.0, 5.0, lo_open=True)
        _check_range("effective_area_m2", self.effective_area_m2, "m^2", 0.0, 10.0, lo_open=True)
        _check_range("polytropic_index", self.polytropic_index, "", 1.0, 1.67)
        _check_range("atmospheric_pressure_pa", self.atmospheric_pressure_pa, "Pa", 0.0, 2e5)


@dataclass(frozen=True)
class DamperParams:
    """Linear viscous damper in parallel with the air spring (one corner)."""

    damping_n_s_per_m: float = 11_085.0
    """c: damping coefficient, N s/m (Table 1). Force on the body -c d(d)/dt (restoring)."""

    def __post_init__(self) -> None:
        _check_range("damping_n_s_per_m", self.damping_n_s_per_m, "N s/m", 0.0, 1e7)


@dataclass(frozen=True)
class TyreParams:
    """Tyre as a bilateral linear spring, always in contact (one wheel)."""

    stiffness_n_per_m: float = 650_000.0
    """k_t: vertical tyre stiffness, N/m (Table 1). Force on the wheel k_t (q - z_t)."""
    rolling_radius_m: float = 0.478
    """Wheel radius, m; geometry for drawing only (assumed: the estimation spec's r_w)."""

    def __post_init__(self) -> None:
        _check_range("stiffness_n_per_m", self.stiffness_n_per_m, "N/m", 0.0, 1e9, lo_open=True)
        _check_range("rolling_radius_m", self.rolling_radius_m, "m", 0.0, 2.0, lo_open=True)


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
        _check_range("cg_distance_m", self.cg_distance_m, "m", 0.0, 20.0, lo_open=True)
        _check_range("track_width_m", self.track_width_m, "m", 0.0, 5.0, lo_open=True)
        _check_range("unsprung_mass_kg", self.unsprung_mass_kg, "kg", 0.0, 1e4, lo_open=True)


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
        _check_range("sprung_mass_kg", self.sprung_mass_kg, "kg", *MASS_RANGE_KG)
        _check_range("empty_mass_kg", self.empty_mass_kg, "kg", *MASS_RANGE_KG)
        _check_range("laden_mass_kg", self.laden_mass_kg, "kg", self.empty_mass_kg,
                     MASS_RANGE_KG[1], lo_open=True)
        _check_range("roll_gyration_radius_m", self.roll_gyration_radius_m, "m", 0.0, 10.0,
                     lo_open=True)
        _check_range("pitch_gyration_radius_m", self.pitch_gyration_radius_m, "m", 0.0, 20.0,
                     lo_open=True)


@dataclass(frozen=True)
class SimulationParams:
    """Numerical settings of the MuJoCo model."""

    timestep_s: float = 0.001
    """Physics step, s (1 ms: sine maxima within 0.2 % of an adaptive ODE solution)."""
    integrator: str = "Euler"
    """MuJoCo integrator: ``"Euler"`` (semi-implicit, default) or ``"RK4"``."""

    def __post_init__(self) -> None:
        _check_range("timestep_s", self.timestep_s, "s", 0.0, 0.01, lo_open=True)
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
        _check_range("gravity_mps2", self.gravity_mps2, "m/s^2", 0.0, 30.0, lo_open=True)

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


def _from_mapping(cls: type, data: dict[str, Any], where: str) -> Any:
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
        elif isinstance(value, bool) or not isinstance(value, (int, float, str)):
            raise ValueError(f"parameter {where}{key} has an invalid value {value!r}")
        else:
            kwargs[key] = float(value) if isinstance(value, int) else value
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
        ValueError: an unknown key or an out-of-range value (names the key).
    """
    p = Path(path_or_name)
    if not p.suffix:
        from busuq.assets import path as asset_path

        p = asset_path("presets", f"{path_or_name}.toml")
    with open(p, "rb") as fh:
        try:
            data = tomllib.load(fh)
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"{p}: invalid TOML: {exc}") from exc
    try:
        return from_dict(data)
    except ValueError as exc:
        raise ValueError(f"{p}: {exc}") from exc


def with_overrides(params: BusParams, overrides: dict[str, Any]) -> BusParams:
    """Return a copy with dotted-path overrides, e.g. ``{"front.damper.damping_n_s_per_m": 9e3}``.

    Raises:
        ValueError: an unknown path (names it and the known fields) or an invalid value.
    """
    for dotted, value in overrides.items():
        parts = dotted.split(".")
        params = _set_path(params, parts, value, dotted)
    return params


def _set_path(obj: Any, parts: list[str], value: Any, dotted: str) -> Any:
    name = parts[0]
    names = [f.name for f in fields(obj)]
    if name not in names:
        raise ValueError(f"unknown parameter {dotted!r}: {name!r} not in {', '.join(names)}")
    if len(parts) == 1:
        current = getattr(obj, name)
        if is_dataclass(current):
            raise ValueError(f"parameter {dotted!r} is a group, not a value")
        if isinstance(current, float):
            value = float(value)
        return replace(obj, **{name: value})
    return replace(obj, **{name: _set_path(getattr(obj, name), parts[1:], value, dotted)})
