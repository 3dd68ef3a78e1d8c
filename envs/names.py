"""Names of every MJCF element of the bus model, kept in one place.

Corners (and wheels) are ordered FL, FR, RL, RR: the paper's suspensions 1-4
(front-left, front-right, rear-left, rear-right; left is +y, front is +x).
"""

from __future__ import annotations

CORNERS: tuple[str, ...] = ("fl", "fr", "rl", "rr")
"""Corner suffixes in the model's order."""

MODEL = "busuq_city_bus_7dof"
SPRUNG_BODY = "sprung_body"
HEAVE_JOINT = "heave"
ROLL_JOINT = "roll"
PITCH_JOINT = "pitch"
BODY_JOINTS: tuple[str, ...] = (HEAVE_JOINT, ROLL_JOINT, PITCH_JOINT)
BODY_GEOM = "body_shell"
GROUND_GEOM = "ground"
LIGHT = "sun"
TRACKING_CAMERA = "side_view"


def wheel_body(c: str) -> str:
    """Unsprung wheel body of corner ``c``."""
    return f"wheel_{c}"


def wheel_joint(c: str) -> str:
    """Vertical slide joint of wheel ``c`` (z_t, m; 0 at static equilibrium)."""
    return f"wheel_{c}_z"


def wheel_geom(c: str) -> str:
    return f"wheel_{c}_tyre"


def body_corner_site(c: str) -> str:
    """Upper mount of the suspension at corner ``c`` on the sprung body."""
    return f"mount_{c}"


def wheel_site(c: str) -> str:
    """Lower mount of the suspension at corner ``c`` on the wheel."""
    return f"hub_{c}"


def deflection_tendon(c: str) -> str:
    """Fixed tendon whose length is the suspension extension d = z_s,i - z_t,i (m)."""
    return f"deflection_{c}"


def spring_actuator(c: str) -> str:
    """Air spring and damper on the tendon: bias = the spring force (the C callback),
    gain = -d(d)/dt, so ctrl is the damping coefficient, N s/m."""
    return f"air_spring_{c}"


def active_actuator(c: str) -> str:
    """Active force in parallel with the spring: force = ctrl, N (extension positive)."""
    return f"active_{c}"


def tyre_actuator(c: str) -> str:
    """Tyre spring; its activation is the road height, ctrl the road velocity."""
    return f"tyre_{c}"


def reservoir_actuator(c: str) -> str:
    """State of an orifice-connected reservoir (only in models that have one): activation
    = the reservoir's relative gas density minus 1 (0 at rest); no force."""
    return f"reservoir_{c}"


WK_FILTER_ACTUATOR = "wk_filter"
"""The ISO 2631-1 W_k comfort filter (env models only): 9 activations (the filter state and
the body's heave velocity one physics step ago), no force."""
WK_FILTER_NUMERIC = "wk_filter_zoh"
"""Custom numeric field of the W_k filter's discretisation: Phi (8 x 8, row-major), Gamma (8)."""

SPRING_ACTUATORS = tuple(spring_actuator(c) for c in CORNERS)
ACTIVE_ACTUATORS = tuple(active_actuator(c) for c in CORNERS)
TYRE_ACTUATORS = tuple(tyre_actuator(c) for c in CORNERS)
RESERVOIR_ACTUATORS = tuple(reservoir_actuator(c) for c in CORNERS)
WHEEL_JOINTS = tuple(wheel_joint(c) for c in CORNERS)
DEFLECTION_TENDONS = tuple(deflection_tendon(c) for c in CORNERS)
