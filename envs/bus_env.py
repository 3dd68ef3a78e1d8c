"""``BusAirSuspension-v0``: the 7-DOF city bus with its fleet's load, one episode per trip.

The class docstring of :class:`BusAirSuspensionEnv` is the specification; the plain NumPy
step of :mod:`busuq.envs.episode_reference` states its arithmetic. The parts live by job:

- :mod:`busuq.envs.settings`: the constructor arguments (:class:`EnvSettings`) and the
  episode mass source (:class:`MassSource`);
- :mod:`busuq.envs.episode`: the env's model (:func:`~busuq.envs.episode.make_bus`) and the
  batched episode logic (:class:`EpisodeCore`: draws, controls, observation, reward,
  termination), shared row for row by this env (one row) and the native vector env
  (:mod:`busuq.envs.vector_env`, ``n`` rows), so both give the same numbers for the same
  seeds; its per-step arithmetic runs in C (:mod:`busuq.envs.episode_native`);
- this module: the Gymnasium class.

``EnvSettings``, ``MassSource``, ``EpisodeCore``, ``REWARD_TERMS``, ``ACTION_MODES`` and
``observation_layout`` are re-exported here, beside the env they configure.
"""

from __future__ import annotations

import copy
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from busuq.envs import names as N
from busuq.envs.episode import (
    RESET_WARNINGS,
    EpisodeCore,
    check_finite_state,
    load_actions,
    make_bus,
    raise_bad_action,
)
from busuq.envs.episode_native import address as _addr
from busuq.envs.episode_reference import REWARD_TERMS, observation_layout
from busuq.envs.model import check_diverged_userdata
from busuq.envs.settings import ACTION_MODES, EnvSettings, MassSource

__all__ = [
    "ACTION_MODES",
    "BusAirSuspensionEnv",
    "EnvSettings",
    "EpisodeCore",
    "INFO_KEYS",
    "MassSource",
    "REWARD_TERMS",
    "observation_layout",
]

#: Keys of ``info`` (reset and step), in order; see the class docstring's Info table.
#: With ``road="route"`` three more follow: the front axle's ``position_m`` along the route,
#: ``position_reported_m`` (the bus's own localisation) and ``speed_mps`` is the speed now.
ROUTE_INFO_KEYS: tuple[str, ...] = ("position_m", "position_reported_m")
INFO_KEYS: tuple[str, ...] = ("mass_kg", "road_class", "speed_mps", "wk_accel_mps2",
                              "wheel_load_n", "deflection_m",
                              *(f"reward_{t}" for t in REWARD_TERMS))


def render_modes() -> list[str]:
    """The render modes this machine supports: ``"rgb_array"`` always (offscreen; headless
    with ``MUJOCO_GL=egl``), ``"human"`` (MuJoCo's passive viewer) only with a display.

    Without a display the viewer cannot start and MuJoCo ends the interpreter, so a mode
    that cannot work is not offered (Gymnasium's ``check_env`` makes an env for every
    listed mode). On Linux a display is ``DISPLAY`` or ``WAYLAND_DISPLAY``; macOS and
    Windows always have one.
    """
    import os
    import sys

    has_display = (not sys.platform.startswith("linux")
                   or bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")))
    return ["human", "rgb_array"] if has_display else ["rgb_array"]


class BusAirSuspensionEnv(gym.Env[NDArray[np.float32], NDArray[np.float32]]):
    """## Description

    A 12 m city bus on four air springs (the 7-DOF model of Li, Jing & Ni 2023: sprung body
    heave, roll and pitch, four unsprung wheels) drives over a random ISO 8608 road. The
    controller sets the four dampers (``semi_active``) or four actuator forces in parallel
    with the passive dampers (``active``) every control period. Unlike other suspension
    environments, the **sprung mass changes every episode**: it is drawn from a fleet mass
    distribution (by default the measured distribution of the paper's bus, mean 15,742 kg,
    std 1,773 kg, left-skewed), and the model is re-parameterised in place for that mass
    (body mass and inertia, air-spring static pressure and height, tyre preloads), starting
    in its static equilibrium. A good controller works for every load the bus carries.

    The air springs are polytropic (``p V^1.3 = const``), evaluated at every physics
    substep by a native MuJoCo callback. The road enters through the tyres and is exactly
    piecewise linear between control instants (sampled at the control rate); the rear
    wheels run in their own tracks (the rear track is narrower than the front one), on a
    road correlated with the front wheels' (``rear_track_offset_m``).

    ``realism="ideal"`` (the default) is the ideal bus: the actuators do what they are
    told at once, the sensors are exact, a preview is the true road. ``realism="as_built"``
    is the bus as built: the dampers and actuators follow their command through a lag (and
    the active ones a transport delay), the sensors are noisy, the velocities are what the
    bus integrates from its accelerometers, and the look-ahead preview is a camera (a window
    4.5-15 m ahead, noise, latency). Each of those values is an argument of its own
    (Arguments below; sources in docs/env.md, "The bus as built").

    ## Action Space

    ``Box(-1, 1, (4,), float32)``, corners FL, FR, RL, RR. Actions outside the space or NaN
    raise ``ValueError`` (never clipped).

    | Num | Action                                  | Min | Max | Type (Unit)            |
    |-----|-----------------------------------------|-----|-----|------------------------|
    | 0-3 | ``semi_active``: damper coefficient c_i | -1  | 1   | damping (N s/m)        |
    | 0-3 | ``active``: actuator force F_i          | -1  | 1   | force (N)              |

    ``semi_active``: ``c_i = c_min + (a_i + 1) / 2 (c_max - c_min)`` with the default range
    1,000-30,000 N s/m; the damper force is ``-c_i d'_i`` (``d'`` the extension rate), so it
    is dissipative only. ``active``: ``F_i = a_i F_max`` (default F_max = 5,000 N) along the
    extension (positive pushes the body up and the wheel down), in parallel with the bus's
    passive damper (``params``' ``damping_n_s_per_m``: 11,085 N s/m in Table 1).

    The command reaches the actuator after ``actuator_delay_steps`` control periods (before
    an episode's first commands arrive, the command at rest: the passive damper
    coefficient, or 0 N), and the applied coefficient / force ``u`` follows it through a
    first-order lag ``tau = actuator_time_constant_s``, exact at every physics step
    (``u' = u_c + (u - u_c) exp(-h / tau)``) and clamped to the actuator's range, so a
    damper stays dissipative through the lag; ``max_force_rate_n_per_s`` limits the
    active force's slew. The lag's state lives in MuJoCo's activations (it survives
    ``copy.deepcopy``; a reset puts it at rest).

    ## Observation Space

    ``Box(-high, high, (20,), float32)`` (+``1 + 2 P`` with a road ``preview``, +18 with
    ``observe_full_state``, +1 with ``observe_mass``, in this order), finite always; values
    beyond a sensor's range saturate at ``high``. Accelerations are the mean over the last
    control period (velocity change / period: an anti-aliased accelerometer sample); the
    reset observation has zero accelerations. ``env.unwrapped.obs_slices`` names the
    entries (:func:`~busuq.envs.episode_reference.observation_layout`); the full-state rows'
    numbers below are those without a preview (with one they move up by ``1 + 2 P``).

    | Num   | Observation                                         | high   | Type (Unit) |
    |-------|-----------------------------------------------------|--------|-------------|
    | 0-3   | body vertical acceleration at the 4 mounts          | 50     | accel. (m/s^2) |
    | 4-7   | deflection d_i = z_s,i - z_t,i (extension +)        | 0.5    | position (m) |
    | 8-11  | suspension deflection rate d'_i                     | 10     | velocity (m/s) |
    | 12-15 | wheel vertical acceleration                         | 500    | accel. (m/s^2) |
    | 16-19 | body vertical velocity at the mounts (*)            | 10     | velocity (m/s) |
    | 20    | *(preview)* ``speed_mps``: the bus's speed (CAN)    | 40     | velocity (m/s) |
    | 21..20+P | *(preview)* ``preview_left_m``: left road at x_1..x_P (***) | 1 | position (m) |
    | 21+P..20+2P | *(preview)* ``preview_right_m``: right road, x_1..x_P | 1 | position (m) |
    | 20-22 | *(full state)* body heave, roll, pitch              | 1      | m, rad, rad    |
    | 23-26 | *(full state)* wheel heights z_t                    | 1      | position (m) |
    | 27-29 | *(full state)* body heave, roll, pitch rates        | 20     | m/s, rad/s     |
    | 30-33 | *(full state)* wheel vertical velocities            | 20     | velocity (m/s) |
    | 34-37 | *(full state)* road height under each wheel         | 1      | position (m) |
    | last  | *(observe_mass)* mass estimate (**)                 | 60,000 | mass (kg)      |

    (*) an integrated accelerometer, as skyhook hardware uses: exact (ideal), or with
    ``velocity_leak_time_constant_s = tau_v > 0`` (as built) what the bus computes, the
    leaky integral ``v_k = lam v_{k-1} + dt a_k`` of the corner accelerometer's reading
    (``lam = exp(-dt / tau_v)``); the deflection rate is then the same leaky integral of
    the corner minus the wheel accelerometer's reading. The readings of the corner and
    wheel accelerometers and of the height sensors carry white noise and a per-episode
    bias (``*_noise_std_*``, ``*_bias_std_*``); the velocities integrate that noise. (**)
    ``m + e`` with
    ``e ~ N(0, mass_noise_std_kg^2)`` drawn once per episode. (***) ``P = preview_points``;
    the left track is FL's and RL's, the right FR's and RR's. The preview positions ``x_j``
    (signed distances along the road from the front axle, positive ahead, increasing) are
    ``env.unwrapped.preview_distances_m`` (:func:`busuq.envs.settings.preview_distances_m`):
    ``preview="lookahead"`` (a forward road sensor, the camera) ``x_j = a + j (b - a) / P``
    with ``(a, b) = preview_range_m`` (ideal ``(0, preview_distance_m)``: ``x_j = j D /
    P``); ``preview="wheelbase"`` (the road the front wheels have crossed) ``x_j = -L + j L
    / P`` with ``L = l_f + l_r`` (``x_P = 0``: the road under the front wheels now). The
    value at ``x_j`` at step ``k`` is the road height of that track's front-wheel profile
    at ``x_j`` ahead of the front axle as measured ``preview_latency_s = tau`` earlier (the
    look-ahead camera only): the road the front wheel meets at ``t_k + x_j / v - tau``,
    ``x_j - v tau`` ahead of it now (:func:`busuq.envs.settings.preview_positions_now_m`;
    bump included; 0 before the road starts), plus a per-episode bias per track
    (``preview_bias_std_m``) and white noise ``N(0, preview_noise_std_m^2)`` per point
    and step. The rear wheels meet that road ``L / v`` later only with
    ``rear_track_offset_m = 0``; otherwise their own, correlated track. What of this a real
    bus has: docs/env.md, "Road preview" and "The bus as built".

    Positions are measured from the static equilibrium of the episode's mass. The sampled
    (true) mass is privileged: it is in ``info["mass_kg"]``, not in the observation.

    ## Rewards

    ``reward = reward_comfort + reward_road_holding + reward_travel + reward_energy +
    reward_termination`` (each term is in ``info`` as ``reward_<term>``, all <= 0):

    - ``reward_comfort = -comfort_weight * a_w(t)^2`` with ``a_w`` the ISO 2631-1 W_k
      weighted vertical CG acceleration (m/s^2) at the control instant: the analogue W_k
      run at the physics step on the integrator's acceleration (exactly discretised;
      within 0.4 dB of ISO 2631-1's table up to 80 Hz); its episode mean is minus the
      squared W_k-weighted RMS.
    - ``reward_road_holding = -road_holding_weight * mean_i (F_d,i / F_t0,i)^2``, dynamic
      wheel load ``F_d = k_t (z_t - q)`` relative to the static tyre load ``F_t0``.
    - ``reward_travel = -travel_weight * mean_i (d_i / stroke_limit_m)^2``.
    - ``reward_energy = -energy_weight * mean_i a_i^2`` (``active`` only, else 0).
    - ``reward_termination = -termination_penalty`` on the step that terminates, else 0.

    :mod:`busuq.envs.episode_reference` computes one step (controls, observation, reward
    terms, termination, truncation) in plain NumPy; it is the specification the native
    per-step code is tested against, step by step.

    ## Info

    ``reset`` and ``step`` return the same keys (at reset the step quantities are those of
    the resting bus: 0):

    | Key | Type (Unit) | Description |
    |-----|-------------|-------------|
    | ``mass_kg`` | float (kg) | the episode's sprung mass (privileged: not observed) |
    | ``road_class`` | str | ISO 8608 class of the episode's road |
    | ``speed_mps`` | float (m/s) | the bus's speed |
    | ``wk_accel_mps2`` | float (m/s^2) | W_k weighted CG vertical acceleration ``a_w`` |
    | ``wheel_load_n`` | (4,) float64 (N) | dynamic wheel loads ``F_d`` (FL, FR, RL, RR) |
    | ``deflection_m`` | (4,) float64 (m) | suspension deflections ``d`` (unsaturated) |
    | ``reward_<term>`` | float | the reward terms above; their sum is the reward |

    ## Starting State

    Rest in the exact static equilibrium of the drawn mass (``qpos = qvel = 0``) on a road
    at height 0 (the ISO profile fades in over its first 10 m). Each reset draws, from the
    env's ``np_random``: the mass (``mass_dist`` truncated to ``mass_range_kg``), a road
    class (uniform over ``road_classes``), a speed (uniform over ``speed_range_mps``), the
    road's seed, and with probability ``bump_probability`` a 0.5 m long (1 - cos) bump.
    ``reset(options=...)`` may fix ``mass_kg``, ``road_class`` and ``speed_mps`` (the random
    stream is unchanged). The sensors' noise and biases, the road preview's noise and its
    bias come from generators seeded by the road's seed
    (:func:`busuq.envs.episode.sensor_noise`, :func:`~busuq.envs.episode.preview_noise`,
    :func:`~busuq.envs.episode.preview_bias`), not from ``np_random``: with or without a
    preview, noisy or not, the same seeds give the same masses, roads and speeds. The
    actuators start at rest (their rest command, every pending command too).

    ## Episode End

    - Termination: a suspension travel ``|d_i| >= stroke_limit_m`` (the bump stops), or a
      wheel lifts off (dynamic wheel load ``F_d,i >= F_t0,i``: the tyre force reaches 0).
    - Truncation: after ``episode_duration_s`` (default 10 s = 1,000 steps).
    - If the physics still diverges (non-finite state, crushed spring), ``step`` raises
      :class:`busuq.envs.model.SimulationDiverged`; it never returns NaN.

    ## Arguments

    | Parameter | Default | Description |
    |-----------|---------|-------------|
    | ``mass_dist`` | ``"real"`` | name, file, ``busuq.uq`` distribution or fixed mass (kg) |
    | ``mass_range_kg`` | None | range (kg) ``mass_dist`` is truncated to; None: the bus's |
    | | | physical range ``params.mass_range_kg`` (empty to fully laden) |
    | ``action_mode`` | ``"semi_active"`` | ``"semi_active"`` or ``"active"`` |
    | ``control_period_s`` | 0.01 | control period (s), a multiple of ``timestep_s`` |
    | ``timestep_s`` | 0.002 | physics step (s); its accuracy: docs/model.md |
    | ``episode_duration_s`` | 10.0 | horizon (s) |
    | ``road_classes`` | ``("A", "B", "C")`` | ISO 8608 classes drawn uniformly |
    | ``speed_range_mps`` | (8, 20) | bus speed range (m/s), uniform |
    | ``bump_probability`` | 0.0 | probability of one bump per episode |
    | ``bump_height_range_m`` | (0.02, 0.06) | bump height range (m) |
    | ``damping_range_n_s_per_m`` | (1,000, 30,000) | semi-active damper range (N s/m) |
    | ``max_active_force_n`` | 5,000 | active force limit F_max (N) |
    | ``comfort_weight`` | 1.0 | weight of the W_k comfort term (1/(m/s^2)^2) |
    | ``road_holding_weight`` | 1.0 | weight of the relative wheel-load term |
    | ``travel_weight`` | 0.1 | weight of the relative travel term |
    | ``energy_weight`` | 0.01 | weight of the active force term |
    | ``termination_penalty`` | 100.0 | penalty on termination |
    | ``stroke_limit_m`` | 0.10 | suspension travel to the bump stops (m; assumed) |
    | ``observe_full_state`` | False | append the full state and the road heights |
    | ``observe_mass`` | False | append a noisy mass estimate |
    | ``mass_noise_std_kg`` | 0.0 | std of the mass estimate's error (kg) |
    | ``preview`` | ``"none"`` | road preview: ``"none"``, ``"lookahead"`` (a forward road |
    | | | sensor) or ``"wheelbase"`` (the road under the front wheels, for the rear) |
    | ``preview_distance_m`` | profile | far end D of the look-ahead window (m, (0, 50]; |
    | | | ideal 6, as built 15; ``"lookahead"``) |
    | ``preview_points`` | 10 | preview points P per track (1-100) |
    | ``preview_noise_std_m`` | profile | std of the preview's white noise per point and step |
    | | | (m, [0, 0.1]; ideal 0, as built 0.003) |
    | ``realism`` | ``"ideal"`` | ``"ideal"`` or ``"as_built"``: the values the arguments |
    | | | below take when left at None |
    | ``actuator_time_constant_s`` | profile | lag tau (s, [0, 0.5]; ideal 0, as built |
    | | | 0.015 semi-active, 0.020 active) |
    | ``actuator_delay_steps`` | profile | transport delay (control periods, 0-20; ideal 0, |
    | | | as built 0 semi-active, 1 active) |
    | ``max_force_rate_n_per_s`` | None | active force slew limit (N/s, > 0); None: none |
    | ``accel_noise_std_mps2`` | profile | corner accelerometers' noise (m/s^2, [0, 5]; 0.03) |
    | ``wheel_accel_noise_std_mps2`` | profile | wheel accelerometers' (m/s^2, [0, 50]; 0.1) |
    | ``deflection_noise_std_m`` | profile | height sensors' (m, [0, 0.01]; as built 0.0005) |
    | ``accel_bias_std_mps2``, ``wheel_accel_bias_std_mps2``, ``deflection_bias_std_m`` | |
    | | 0 | std of each sensor's per-episode bias (same units and ranges) |
    | ``velocity_leak_time_constant_s`` | profile | tau_v of the integrated velocities (s, |
    | | | [0, 1000]; 0: exact (ideal); as built 1.0) |
    | ``preview_range_m`` | profile | the camera's window (a, b) (m, 0 <= a < b <= 50; |
    | | | ideal (0, D), as built (4.5, 15)); ``"lookahead"`` only |
    | ``preview_bias_std_m`` | 0 | std of the preview's per-episode bias per track (m) |
    | ``preview_latency_s`` | profile | the camera's latency (s, [0, 0.5]; as built 0.05); |
    | | | ``"lookahead"`` only |
    | ``rear_track_offset_m`` | params | lateral offset of the rear wheels from the front |
    | | | tracks (m, [0, 1]; default half the track-width difference, 0.1075 m) |
    | ``road`` | ``"iso8608"`` | ``"iso8608"`` (a random road per episode) or ``"route"`` |
    | ``route`` | None | the route (``road="route"``): a route file or a seed |
    | ``run`` | None | the route's run seed (None: drawn per episode) |
    | ``route_map`` | None | the route map file of ``preview="map"`` (docs/route.md) |
    | ``map_localisation_std_m`` | 0.3 | the map preview's localisation error (m) |
    | ``map_localisation_time_constant_s`` | 10 | its correlation time (s) |
    | ``params`` | Table 1 | :class:`busuq.envs.params.BusParams` |
    | ``render_mode`` | None | ``"rgb_array"`` (``MUJOCO_GL=egl`` headless) or ``"human"`` |
    | | | (needs a display; listed in ``metadata["render_modes"]`` only where there is one) |
    | ``width``, ``height`` | 480, 270 | image size (pixels) |

    ``dt = timestep_s * frame_skip`` is the control period (``env.unwrapped.dt``).

    ## Version History

    - v0: initial version. Revisions that kept the id (the dynamics, reward and default
      observation unchanged): the masses are drawn from ``mass_dist`` truncated to the
      bus's physical range by default (the first releases truncated to the model's
      5,000-40,000 kg); an optional road preview (``preview``, ``preview_distance_m``,
      ``preview_points``, ``preview_noise_std_m``) adds the speed and the previewed road
      heights to the observation, and the default ``preview="none"`` leaves every number
      (observations, rewards, random stream) unchanged.
    - v0, the bus as built: ``realism`` and the arguments of its profile (actuator lag and
      delay, sensor noise and biases, integrated velocities, the camera's window, bias
      and latency); the default ``"ideal"`` keeps the observations bit for bit. Two
      corrections change numbers on purpose: the W_k comfort filter runs at the physics
      step (the 100 Hz filter weighted 31.5 Hz at 0.67x and nothing above 50 Hz), and the
      rear wheels run in their own tracks (``rear_track_offset_m=0`` restores the old
      roads, and with it the old observations bit for bit).
    """

    metadata = {"render_modes": render_modes(), "render_fps": 100}

    def __init__(self, *, render_mode: str | None = None, width: int = 480, height: int = 270,
                 **kwargs: Any) -> None:
        self.settings = EnvSettings.from_kwargs(**kwargs)
        modes = render_modes()
        if render_mode == "human" and "human" not in modes:
            raise ValueError("render_mode='human' needs a display (neither DISPLAY nor "
                             "WAYLAND_DISPLAY is set); headless, use render_mode='rgb_array' "
                             "with MUJOCO_GL=egl")
        if render_mode is not None and render_mode not in modes:
            raise ValueError(f"render_mode={render_mode!r} is not one of {modes} or None")
        self.render_mode = render_mode
        self.width, self.height = int(width), int(height)
        self.bus = make_bus(self.settings)
        self.model = self.bus.model
        self.data = self.bus.make_data()
        self.frame_skip = self.settings.frame_skip
        self.core = EpisodeCore(self.settings, self.bus, 1)
        self.metadata = {**self.metadata, "render_modes": modes,
                         "render_fps": int(round(1.0 / self.dt))}
        self.action_space = spaces.Box(-1.0, 1.0, (4,), np.float32)
        high = self.core.obs_high.astype(np.float32)
        self.observation_space = spaces.Box(-high, high, dtype=np.float32)
        self.obs_slices = self.core.layout
        #: ``(P,)`` road preview positions relative to the front axle, m (empty without
        #: a preview; :func:`busuq.envs.settings.preview_distances_m`)
        self.preview_distances_m = self.core.preview_distances_m.copy()
        self._warn_ids = np.array([int(w) for w in RESET_WARNINGS])
        self._bind_data()
        # info: the W_k column, and one block of Y holding the deflections and wheel loads
        yc = self.core.y_cols
        self._wk_col = yc["wk"]
        d0, l0 = yc["deflection"].start, yc["load"].start
        self._block = slice(min(d0, l0), max(d0, l0) + 4)
        self._block_defl = slice(d0 - self._block.start, d0 - self._block.start + 4)
        self._block_load = slice(l0 - self._block.start, l0 - self._block.start + 4)
        self._episode_info: list[Any] = []
        self._renderer = None
        self._viewer = None
        self._needs_reset = True

    @property
    def spec(self) -> Any:
        """The ``EnvSpec`` ``gym.make`` gave the env, with ``max_episode_steps`` set to the
        env's own episode length (``episode_duration_s`` / control period, 1,000 steps by
        default); None for an env made without ``gym.make``.

        The env truncates its episodes itself, so no ``TimeLimit`` is registered (a fixed
        registered length would cut longer episodes short); the spec still says how long
        an episode is.
        """
        return self.__dict__.get("_spec")

    @spec.setter
    def spec(self, value: Any) -> None:
        if value is not None and value.max_episode_steps is None:
            import dataclasses

            value = dataclasses.replace(value, max_episode_steps=self.settings.horizon)
        self.__dict__["_spec"] = value

    #: attributes that are views of, or addresses into, this env's MjData and buffers
    _BOUND = ("_userdata", "_warn_number", "_a", "_q1", "_obs", "_flags", "_act_tyre",
              "_step_args", "_obs_args", "_renderer", "_viewer")

    def _bind_data(self) -> None:
        """Views of ``self.data`` and the step buffers with their addresses (native core)."""
        d = self.data
        self._userdata = d.userdata
        # live view of MuJoCo's warning counters (a bad qpos/qvel/qacc resets the data and
        # counts a warning; reset_data clears them)
        self._warn_number = d.warning.number
        self._no_warnings = bytes(self._warn_number.nbytes)  # all counters 0
        self._a = np.zeros((1, 4))
        self._q1 = np.zeros((1, 4))
        self._obs = np.zeros((1, self.core.obs_dim), np.float32)
        self._flags = np.zeros(2, dtype=bool)  # terminated, truncated
        self._act_tyre = d.act[None, :][:, self.core.tyre_act_sl]
        if not np.shares_memory(self._act_tyre, d.act):  # pragma: no cover - model layout
            raise ValueError("the tyre activations must be consecutive actuators")
        self._step_args = (_addr(self._a), _addr(d.ctrl), d.ctrl.size, _addr(self._q1))
        self._obs_args = (_addr(d.qpos), 7, _addr(d.qvel), 7, _addr(d.act), d.act.size,
                          _addr(self._q1), _addr(self._a), _addr(self._obs),
                          _addr(self._flags), _addr(self._flags) + 1)

    def __deepcopy__(self, memo: dict) -> BusAirSuspensionEnv:
        new = type(self).__new__(type(self))
        memo[id(self)] = new
        for k, v in self.__dict__.items():
            if k not in self._BOUND:
                new.__dict__[k] = copy.deepcopy(v, memo)
        new._renderer = new._viewer = None
        new._bind_data()
        return new

    @property
    def dt(self) -> float:
        """Control period, s (``timestep * frame_skip``)."""
        return float(self.model.opt.timestep) * self.frame_skip

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[NDArray[np.float32], dict]:
        super().reset(seed=seed)
        core = self.core
        core.draw_episodes([0], [self.np_random], [options])
        self.bus.set_mass(core.mass_kg[0])
        self.bus.reset_data(self.data)
        self._needs_reset = False
        self._episode_info = [float(core.mass_kg[0]), str(core.road_class[0]),
                              float(core.speed_mps[0])]
        return core.obs_rows()[0], self._info()

    def step(self, action: Any) -> tuple[NDArray[np.float32], float, bool, bool, dict]:
        if self._needs_reset:
            raise RuntimeError("call reset() before step() (and after an episode ended)")
        core = self.core
        load_actions(action, self._a, (4,))
        a_ptr, ctrl_ptr, nu, q1_ptr = self._step_args
        bad = core.native.controls(a_ptr, ctrl_ptr, nu, None, 1, q1_ptr)
        if bad:
            raise_bad_action(self._a[0, bad - 1])
        d = self.data
        mujoco.mj_step(self.model, d, nstep=self.frame_skip)
        self._act_tyre[...] = self._q1
        if self._userdata[0] != 0.0:
            check_diverged_userdata(self._userdata)
        nonfinite = core.native.observe(*self._obs_args)
        # (comparing the counters' bytes with zeros: a third of ``.any()``'s cost per step)
        if nonfinite or self._warn_number.tobytes() != self._no_warnings:
            check_finite_state(d.qpos[None], d.qvel[None],
                               self._warn_number[self._warn_ids][None].sum(axis=1), d.time)
        term, trunc = bool(self._flags[0]), bool(self._flags[1])
        if term or trunc:
            self._needs_reset = True
        if self.render_mode == "human":
            self.render()
        return self._obs[0].copy(), float(core.reward[0]), term, trunc, self._info()

    def _info(self) -> dict[str, Any]:
        c = self.core
        y = c.Y[0]
        block = y[self._block].copy()  # one copy; the two entries are views of it
        values = self._episode_info + [y[self._wk_col].item(), block[self._block_load],
                                       block[self._block_defl]] + c.terms[0].tolist()
        info = dict(zip(INFO_KEYS, values, strict=True))
        if c.route is not None:
            now = c.route_info(slice(0, 1))
            info["speed_mps"] = float(now["speed_mps"][0])
            for key in ROUTE_INFO_KEYS:
                info[key] = float(now[key][0])
        return info

    # ------------------------------------------------------------------ rendering
    def render(self) -> NDArray[np.uint8] | None:
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode= to "
                            "BusAirSuspension-v0")
            return None
        if self.render_mode == "rgb_array":
            if self._renderer is None:
                try:
                    self._renderer = mujoco.Renderer(self.model, self.height, self.width)
                except mujoco.FatalError as exc:
                    raise RuntimeError(
                        f"render_mode='rgb_array': no OpenGL context ({exc}); without a "
                        f"display set MUJOCO_GL=egl (or osmesa) before mujoco is imported"
                    ) from None
            self._renderer.update_scene(self.data, camera=N.TRACKING_CAMERA)
            return self._renderer.render()
        if self._viewer is None:  # pragma: no cover - needs a display
            from mujoco import viewer

            self._viewer = viewer.launch_passive(self.model, self.data)
        self._viewer.sync()  # pragma: no cover
        return None

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if self._viewer is not None:  # pragma: no cover
            self._viewer.close()
            self._viewer = None
