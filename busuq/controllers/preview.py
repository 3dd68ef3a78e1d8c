"""The road ahead of each wheel on the control-rate grid, from the env's road preview.

The env's preview (``preview="lookahead"`` or ``"wheelbase"``) observes the road height of
the left and right tracks at ``P`` signed distances ``x_j`` relative to the front axle
(``env.unwrapped.preview_distances_m``): the front wheel of that track meets the height at
``x`` at time ``t_k + x / v``, the rear wheel at ``t_k + (x + L) / v`` (``v`` the observed
``speed_mps``, ``L`` the wheelbase). :class:`RoadPreview` turns it into the sequence the
preview controllers use, ``r_{k+n}`` for ``n = 0, 1, ..., N`` per wheel (FL, FR, RL, RR):

- ``n = 0``: the road under the wheel now, ``road_m`` of the full state (privileged);
- a wheel's known future, linearly interpolated at ``t = n dt``: the front wheels'
  ``x = n v dt`` and the rear wheels' ``x = n v dt - L``; in ``lookahead`` mode the front
  wheels know ``D / v`` ahead (``D = x_P``, the look-ahead range) and the rear wheels
  ``(L + D) / v``: the part ``x < 0`` is the road the front wheel of the track has crossed,
  which the controller remembers (the front ``road_m`` of the last ``L / v`` seconds: a row
  state, reset with the episode); in ``wheelbase`` mode the front wheels know nothing ahead
  and the rear wheels ``L / v`` (``x`` in ``[-L, 0]``, nodes ``road_m`` of the rear wheel at
  ``x = -L`` and the preview points);
- beyond its known future, the conditional mean of the random-walk road model,
  ``r_{k+N_i+m} = a^m r_{k+N_i}`` (:mod:`busuq.controllers.linear`), so one gain sequence of
  length ``N`` serves every speed and wheel (its last gain is the geometric tail).

``preview="none"``: ``N = 0``, the road now only (the LQR).

``preview="map"`` (a route's map preview: the camera's layout, then the map's std at the
same points) is ``lookahead`` with the map's heights taken as far as the map is trusted:
a point whose std ``s_j`` exceeds ``map_trust_std_m`` (default 0.01 m: a built map's std is
a few tenths of a mm, the camera's noise 3 mm, the map's where it has no data 0.05 m) is
blended with the random-walk prediction from the road now, ``w r_map + (1 - w) a^{n_j}
r_0`` with ``w = (map_trust_std_m / s_j)^2`` and ``n_j = x_j / (v dt)`` (``w = 1`` at
or below it): a perfect map is the look-ahead preview, an unknown or bad one tends to the
no-preview prediction.

The sequence's length is capped by time: ``N <= preview_horizon_s / dt`` (default 8 s: the
rear wheels' reach ``(L + D) / v`` at the slowest speed the env and the recipes use, 3 m/s,
is 4.95 s with the 6 m look-ahead and 7.95 s with the as-built camera's 15 m, so nothing
changes there; the preview gains have long decayed by then; at a route's 0.5 m/s creep
the reach would be 30-48 s, 3,000-4,800 steps): beyond ``N`` the
random-walk tail, as beyond the reach. On a route the sequence is sized for its creep
speed from the start.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from busuq.utils.validation import check_choice, check_count, check_number

__all__ = ["PREVIEW_MODES", "CameraRoadPreview", "RoadPreview", "preview_requirements"]

#: Preview modes of the env and the preview controllers.
PREVIEW_MODES: tuple[str, ...] = ("none", "lookahead", "wheelbase", "map")
#: The longest preview sequence, s (the preview gains have decayed by then).
PREVIEW_HORIZON_S = 8.0
#: The map preview's std up to which its heights are taken as they are, m.
MAP_TRUST_STD_M = 0.01


def preview_requirements(preview: str, preview_distance_m: float | None,
                         preview_points: int | None) -> dict[str, Any]:
    """The env keywords of a preview choice (``{}`` for ``"none"``); values are checked."""
    check_choice("preview", preview, PREVIEW_MODES)
    out: dict[str, Any] = {}
    if preview == "none":
        return out
    out["preview"] = preview
    if preview_points is not None:
        out["preview_points"] = check_count("preview_points", preview_points, 1, 100)
    if preview in ("lookahead", "map") and preview_distance_m is not None:
        out["preview_distance_m"] = check_number("preview_distance_m", preview_distance_m, "m",
                                                 0.0, 50.0, lo_open=True)
    return out


class RoadPreview:
    """Future road samples per row from the observation (see the module docstring).

    Args:
        env: the unwrapped env (``settings``, ``obs_slices``, ``preview_distances_m``).
        mode: ``"none"``, ``"lookahead"``, ``"wheelbase"`` or ``"map"`` (must be the
            env's).
        road_leak: ``a`` of the random-walk model beyond the known future.
        preview_distance_m, preview_points: the controller's choices (None: the env's); a
            value different from the env's is an error.
        preview_horizon_s: the longest sequence, s (module docstring).
        map_trust_std_m: ``preview="map"``: the std up to which the map is taken as it is,
            m (module docstring).

    Attributes:
        n_steps: ``N``, the number of steps ahead of :meth:`samples` (grows if a row's speed
            needs more, up to ``preview_horizon_s``).
    """

    def __init__(self, env: Any, mode: str, road_leak: float, *,
                 preview_distance_m: float | None = None,
                 preview_points: int | None = None,
                 preview_horizon_s: float = PREVIEW_HORIZON_S,
                 map_trust_std_m: float = MAP_TRUST_STD_M) -> None:
        preview_requirements(mode, preview_distance_m, preview_points)
        self.horizon_s = check_number("preview_horizon_s", preview_horizon_s, "s", 0.0, 60.0,
                                      lo_open=True)
        self.map_trust_std_m = check_number("map_trust_std_m", map_trust_std_m, "m", 0.0,
                                            1.0, lo_open=True)
        s = env.settings
        have = getattr(s, "preview", "none")
        if mode != have:
            raise ValueError(f"preview={mode!r} needs an env with preview={mode!r} "
                             f"(the env has preview={have!r})")
        self.mode = mode
        self.a = float(road_leak)
        self.dt = float(s.control_period_s)
        self.max_steps = max(1, int(np.floor(self.horizon_s / self.dt + 1e-9)))
        self.slices = env.obs_slices
        self.wheelbase_m = float(s.bus_params().wheelbase_m)
        self.n_steps = 0
        self._hist = np.zeros((0, 1, 2))
        # the travel of every remembered step, in units of the row's first step (1.0 each
        # at a constant speed), and that unit (NaN: a new episode) and the last speed
        self._inc = np.ones((0, 1))
        self._unit = np.zeros(0)
        self._v_last = np.zeros(0)
        self._apow = np.ones(1)
        if mode == "none":
            return
        for name, mine in (("preview_distance_m", preview_distance_m),
                           ("preview_points", preview_points)):
            theirs = getattr(s, name)
            if mine is not None and not (mode == "wheelbase" and name == "preview_distance_m") \
                    and float(mine) != float(theirs):
                raise ValueError(f"{name}={mine!r} differs from the env's {name}={theirs!r}")
        x = np.asarray(env.preview_distances_m, float)
        self.x = x
        L = self.wheelbase_m
        v_min = float(s.speed_range_mps[0])
        if getattr(s, "road", None) == "route":  # a route's runs creep through its stops
            v_min = min(v_min, 0.5)
        if mode in ("lookahead", "map"):
            self.front_range_m, self.rear_range_m = float(x[-1]), float(x[-1]) + L
            self.nodes = np.r_[0.0, x]  # node 0: the road under the front wheel now
        else:
            self.front_range_m, self.rear_range_m = 0.0, L
            self.nodes = np.r_[-L, x]  # node 0: the road under the rear wheel now
        self._ensure(v_min)

    def _ensure(self, v_min: float) -> None:
        """Size ``N`` and the history for speeds down to ``v_min``."""
        n = int(np.floor(self.rear_range_m / (v_min * self.dt) + 1e-9))
        self.n_steps = min(max(self.n_steps, n), self.max_steps)
        if self.mode in ("lookahead", "map"):
            h = int(np.ceil(self.wheelbase_m / (v_min * self.dt))) + 2
            if self._hist.shape[1] < h:
                grown = np.zeros((self._hist.shape[0], h, 2))
                grown[:, :self._hist.shape[1]] = self._hist
                self._hist = grown
                inc = np.ones((self._inc.shape[0], h))
                inc[:, :self._inc.shape[1]] = self._inc
                self._inc = inc

    def reset_rows(self, rows: NDArray[np.bool_]) -> None:
        """Forget the remembered road of ``rows`` (a new episode: the road before it is 0)."""
        if self._hist.shape[0] != rows.shape[0]:
            n = rows.shape[0]
            self._hist = np.zeros((n, self._hist.shape[1], 2))
            self._inc = np.ones((n, self._hist.shape[1]))
            self._unit = np.full(n, np.nan)
            self._v_last = np.zeros(n)
        else:
            self._hist[rows] = 0.0
            self._inc[rows] = 1.0
            self._unit[rows] = np.nan

    def samples(self, obs: NDArray[np.float64]) -> NDArray[np.float64]:
        """``(n, N + 1, 4)``: ``r_{k+n}`` per wheel (FL, FR, RL, RR), m.

        In ``lookahead`` and ``map`` mode this also records the road under the front wheels
        now: call it once per control step.
        """
        road = obs[:, self.slices["road_m"]]
        n = obs.shape[0]
        if self.mode == "none":
            return road[:, None, :].copy()
        v = obs[:, self.slices["speed_mps"]][:, 0]
        if not np.all(v > 0.0):
            raise ValueError(f"speed_mps={v.min()!r} m/s: the preview needs a positive speed")
        self._ensure(float(v.min()))
        N, dt, L = self.n_steps, self.dt, self.wheelbase_m
        ahead_mode = self.mode in ("lookahead", "map")
        if ahead_mode:
            if self._hist.shape[0] != n:
                self.reset_rows(np.ones(n, dtype=bool))
            self._hist[:, 1:] = self._hist[:, :-1].copy()
            self._hist[:, 0] = road[:, :2]
            # the travel since the last step (the mean of the two speeds), in the row's unit
            new = np.isnan(self._unit)
            self._unit[new] = v[new] * dt
            self._v_last[new] = v[new]
            self._inc[:, 1:] = self._inc[:, :-1].copy()
            self._inc[:, 0] = (0.5 * (self._v_last + v) * dt) / self._unit
            self._v_last = v.copy()
        steps = np.arange(N + 1)
        vdt = v * dt
        left = obs[:, self.slices["preview_left_m"]]
        right = obs[:, self.slices["preview_right_m"]]
        if self.mode == "map":
            left, right = self._trusted(obs, road, vdt, left, right)
        # the nodes' values per wheel (n, 4, P + 1): node 0 is the road now under the front
        # wheel of the track (lookahead) or under the rear wheel (wheelbase)
        first = road[:, :2] if ahead_mode else road[:, 2:]
        track = np.stack([np.c_[first[:, 0], left], np.c_[first[:, 1], right]], axis=1)
        values = track[:, [0, 1, 0, 1]]
        offset = np.array([0.0, 0.0, -L, -L])
        reach = np.array([self.front_range_m] * 2 + [self.rear_range_m] * 2)
        known = np.minimum(np.floor(reach[None, :] / vdt[:, None] + 1e-9).astype(int),
                           N)  # (n, 4): the last step each wheel's preview reaches
        # only the steps within each wheel's reach are interpolated (at a route's creep
        # speed all N, at 10 m/s about 120 of 800); past it, the random-walk prediction
        r_i, k_i, w_i = np.nonzero(steps[None, :, None] <= known[:, None, :])
        x = k_i * vdt[r_i] + offset[w_i]
        vals = self._interp(values, r_i, w_i, x)
        if ahead_mode:  # the rear wheels' road the front wheels crossed
            past = (x < 0.0) & (w_i >= 2)
            if past.any():
                rp = r_i[past]
                vals[past] = self._history(rp, w_i[past], self._steps_back(rp, -x[past], vdt))
        seq = np.empty((n, N + 1, 4))
        seq[r_i, k_i, w_i] = vals
        seq[:, 0, :] = road
        last = np.take_along_axis(seq, known[:, None, :], axis=1)  # (n, 1, 4)
        ahead = steps[None, :, None] - known[:, None, :]
        if self._apow.size <= N:
            self._apow = self.a ** np.arange(N + 1)
        return np.where(ahead <= 0, seq, last * self._apow[np.maximum(ahead, 0)])

    def _trusted(self, obs: NDArray, road: NDArray, vdt: NDArray, left: NDArray,
                 right: NDArray) -> tuple[NDArray, NDArray]:
        """The map's heights blended with the random-walk prediction from the road now
        where their std exceeds ``map_trust_std_m`` (module docstring)."""
        out = []
        for side, track, name in ((0, left, "preview_std_left_m"),
                                  (1, right, "preview_std_right_m")):
            std = obs[:, self.slices[name]]
            w = np.minimum(1.0, (self.map_trust_std_m / np.maximum(std, 1e-12)) ** 2)
            predicted = road[:, side:side + 1] * self.a ** (self.x[None, :] / vdt[:, None])
            out.append(np.where(w >= 1.0, track, w * track + (1.0 - w) * predicted))
        return out[0], out[1]

    def _interp(self, values: NDArray, rows: NDArray, wheels: NDArray,
                x: NDArray) -> NDArray:
        """Linear interpolation of ``values (n, 4, P + 1)`` on :attr:`nodes`: row
        ``rows[e]``, wheel ``wheels[e]`` at ``x[e]`` (clamped to the nodes' range)."""
        nodes = self.nodes
        xc = np.clip(x, nodes[0], nodes[-1])
        i = np.clip(np.searchsorted(nodes, xc, side="right") - 1, 0, nodes.size - 2)
        w = (xc - nodes[i]) / (nodes[i + 1] - nodes[i])
        lo = values[rows, wheels, i]
        return lo + w * (values[rows, wheels, i + 1] - lo)

    def _steps_back(self, rows: NDArray, d_m: NDArray, vdt: NDArray) -> NDArray:
        """The (fractional) steps ago the front axle was ``d_m[e]`` behind where row
        ``rows[e]`` is now: ``d / (v dt)`` where the row has driven at one speed over its
        history, else by the remembered travel of each step (a bus that brakes or
        accelerates)."""
        m = d_m / vdt[rows]
        steady = np.all(self._inc == 1.0, axis=1)
        for row in np.unique(rows[~steady[rows]]):
            on = rows == row
            travel = np.r_[0.0, np.cumsum(self._inc[row])]  # (H + 1,) units, increasing
            q = d_m[on] / self._unit[row]
            j = np.clip(np.searchsorted(travel, q, side="right") - 1, 0, travel.size - 2)
            m[on] = j + (q - travel[j]) / (travel[j + 1] - travel[j])
        return m

    def _history(self, rows: NDArray, wheels: NDArray, m: NDArray) -> NDArray:
        """The front road of wheel ``wheels[e]``'s track ``m[e]`` steps ago in row
        ``rows[e]`` (fractional)."""
        hist = self._hist  # (n, H, 2)
        mc = np.clip(m, 0.0, hist.shape[1] - 1.0)
        i = np.minimum(np.floor(mc).astype(int), hist.shape[1] - 2)
        w = mc - i
        tracks = wheels % 2
        lo = hist[rows, i, tracks]
        return lo + w * (hist[rows, i + 1, tracks] - lo)


class CameraRoadPreview(RoadPreview):
    """The road ahead from a preview camera: noisy, late measurements, remembered.

    The env's ``lookahead`` preview as a camera (``preview_range_m = (near, far)``, white
    height noise ``noise_std_m``, latency ``latency_s``): the value ``j`` observed at step
    ``k`` is the road at ``x_j - v latency`` ahead of the front axle now
    (``x_j`` = ``env.preview_distances_m``), plus the noise. Each row keeps a map of its
    two tracks on a grid of cells along the road, ``c0 = max(v0, MIN_CELL_SPEED_MPS) dt``
    long (``v0`` the row's speed at its episode's first step: at a constant speed one cell
    per control step), placed by the row's own travel (``u``, in cells, advanced by
    ``v dt / c0`` every step, so a bus that brakes or accelerates keeps every measurement
    where it was taken): every measurement is added to its two neighbouring cells with
    linear weights, a cell's height is the weighted mean of what it received (each point of
    the road is seen at many steps while it crosses the window, so the noise averages out),
    and the cell under the front wheels now is set to ``road_m`` (the privileged road under
    the wheels, as :class:`RoadPreview`). From the map, ``r_{k+n}``: the front wheels at
    ``u + n v dt / c0``, the rear wheels ``L / c0`` behind (linearly between cells; the
    speed now held over the horizon); cells the camera has not seen yet (at the start of an
    episode) linearly between the nearest seen ones; beyond the farthest seen cell, the
    random-walk prediction (:class:`RoadPreview`), ``a^m`` after ``m`` control steps. The
    near limit costs nothing once the bus has driven ``near``: the road between the bumper
    and the camera's window was measured before.

    Args:
        env: the unwrapped env (``preview="lookahead"``).
        road_leak: ``a`` of the random-walk model beyond the known future.
        noise_std_m: the camera's noise std, m (all measurements weigh the same; kept for
            the record).
        latency_s: the camera's latency, s.
        preview_distance_m, preview_points: as :class:`RoadPreview`.
    """

    #: the weight of the road under the wheels (exact) against one camera measurement
    TRUTH_WEIGHT = 1e12
    #: the slowest speed whose control step is a cell (a bus that starts slower, a route's
    #: creep through a stop, gets 3 cm cells)
    MIN_CELL_SPEED_MPS = 3.0

    def __init__(self, env: Any, road_leak: float, *, noise_std_m: float, latency_s: float,
                 preview_distance_m: float | None = None,
                 preview_points: int | None = None) -> None:
        super().__init__(env, "lookahead", road_leak, preview_distance_m=preview_distance_m,
                         preview_points=preview_points)
        self.noise_std_m = check_number("noise_std_m", noise_std_m, "m", 0.0, 1.0)
        self.latency_s = check_number("latency_s", latency_s, "s", 0.0, 10.0)
        self.far_m = float(self.x[-1])
        self._u = np.zeros(0)  # (n,) the front axle's travel, cells (NaN: a new episode)
        self._c0 = np.zeros(0)  # (n,) the row's cell, m
        self._front = np.zeros(0, dtype=np.int64)  # (n,) the farthest cell cleared
        self._w = np.zeros((0, 1, 2))
        self._wy = np.zeros((0, 1, 2))
        self._size(float(env.settings.speed_range_mps[0]))

    def _size(self, v_min: float, cell: float | None = None) -> None:
        """The ring's length for speeds down to ``v_min`` (the longest sequence ahead) and
        cells down to ``cell`` m (history ``L`` behind; default the cell of ``v_min``)."""
        self._ensure(v_min)
        if cell is None:
            cell = max(v_min, self.MIN_CELL_SPEED_MPS) * self.dt
        self._back = int(np.ceil(self.wheelbase_m / cell)) + 2
        h = self._back + self.n_steps + int(np.ceil(self.far_m / cell)) + 8
        if self._w.shape[1] < h:
            n = self._w.shape[0]
            self._w = np.zeros((n, h, 2))
            self._wy = np.zeros((n, h, 2))
            self._u = np.full(n, np.nan)  # every row starts again
            self._c0 = np.ones(n)
            self._front = np.zeros(n, dtype=np.int64)

    def reset_rows(self, rows: NDArray[np.bool_]) -> None:
        n = rows.shape[0]
        if self._w.shape[0] != n:
            h = self._w.shape[1]
            self._w = np.zeros((n, h, 2))
            self._wy = np.zeros((n, h, 2))
            self._u = np.full(n, np.nan)
            self._c0 = np.ones(n)
            self._front = np.zeros(n, dtype=np.int64)
        self._w[rows] = 0.0
        self._wy[rows] = 0.0
        self._u[rows] = np.nan

    def samples(self, obs: NDArray[np.float64]) -> NDArray[np.float64]:
        road = obs[:, self.slices["road_m"]]
        n = obs.shape[0]
        v = obs[:, self.slices["speed_mps"]][:, 0]
        if not np.all(v > 0.0):
            raise ValueError(f"speed_mps={v.min()!r} m/s: the preview needs a positive speed")
        if self._w.shape[0] != n:
            self.reset_rows(np.ones(n, dtype=bool))
        rows = np.arange(n)
        vdt = v * self.dt
        for _ in range(2):  # the rows' cells, then the ring for the smallest (which may
            new = np.isnan(self._u)  # start every row again: their cells then anew)
            self._c0[new] = np.maximum(v[new], self.MIN_CELL_SPEED_MPS) * self.dt
            self._size(float(v.min()), float(self._c0.min()))
        H = self._w.shape[1]
        new = np.isnan(self._u)
        c0 = self._c0
        r = vdt / c0  # cells per step: 1.0 at the episode's first speed (above 3 m/s)
        self._u = np.where(new, 0.0, self._u + r)
        u = self._u
        k = np.floor(u).astype(np.int64)
        ahead = np.ceil(self.far_m / c0).astype(np.int64) + 2  # cells the camera reaches
        # the cells about to enter the window ahead hold old ones: clear them
        front = k + ahead
        self._front[new] = front[new] - 1
        for s in range(1, int(np.max(front - self._front, initial=0)) + 1):
            idx = self._front + s
            on = idx <= front
            self._w[rows[on], idx[on] % H] = 0.0
            self._wy[rows[on], idx[on] % H] = 0.0
        self._front = np.maximum(self._front, front)
        # the road under the front wheels now: exact
        now = np.floor(u + 0.5).astype(np.int64) % H
        self._w[rows, now] = self.TRUTH_WEIGHT
        self._wy[rows, now] = self.TRUTH_WEIGHT * road[:, :2]
        # the camera's points, where they were measured (latency_s ago)
        g = u[:, None] + (self.x[None, :] - v[:, None] * self.latency_s) / c0[:, None]
        g = np.maximum(g, u[:, None])  # not behind the wheels
        i0 = np.floor(g).astype(np.int64)
        w1 = g - i0
        meas = np.stack([obs[:, self.slices["preview_left_m"]],
                         obs[:, self.slices["preview_right_m"]]], axis=-1)  # (n, P, 2)
        r3 = np.broadcast_to(rows[:, None], i0.shape)
        for idx, w in ((i0, 1.0 - w1), (i0 + 1, w1)):
            np.add.at(self._w, (r3, idx % H), np.repeat(w[..., None], 2, axis=-1))
            np.add.at(self._wy, (r3, idx % H), w[..., None] * meas)
        # the map over [k - back, k + max(N, reach)]; cells past the reach are unknown
        N, B = self.n_steps, self._back
        off = np.arange(-B, max(N, int(ahead.max())) + 1)
        C = off.size
        cells = k[:, None] + off[None, :]
        ring = cells % H
        w = self._w[rows[:, None], ring]  # (n, C, 2)
        wy = self._wy[rows[:, None], ring]
        known = (w > 0.0) & (off[None, :, None] <= ahead[:, None, None]) \
            & (cells[..., None] >= 0)
        vals = np.where(known, wy / np.where(known, w, 1.0), 0.0)
        filled = _fill(np.moveaxis(vals, 1, -1), np.moveaxis(known, 1, -1), self.a)
        filled = np.moveaxis(filled, -1, 1)  # (n, C, 2)
        steps = np.arange(N + 1)
        frac = u - k  # 0 at a constant speed
        ahead_cells = steps[None, :] * r[:, None]  # (n, N + 1)
        seq = np.empty((n, N + 1, 4))
        # the front wheels: at u + n r (on a cell at a constant speed)
        pf = (B + frac)[:, None] + ahead_cells
        j0 = np.minimum(np.floor(pf).astype(np.int64), C - 1)
        f = pf - j0
        lo = filled[rows[:, None], j0]
        hi = filled[rows[:, None], np.minimum(j0 + 1, C - 1)]
        seq[:, :, :2] = np.where(f[..., None] == 0.0, lo, lo + f[..., None] * (hi - lo))
        # the rear wheels: L behind the front axle, between cells
        pos = (B + frac)[:, None] + ahead_cells - self.wheelbase_m / c0[:, None]
        pos = np.clip(pos, 0.0, C - 1.0)
        j0 = np.minimum(np.floor(pos).astype(np.int64), C - 2)
        f = (pos - j0)[..., None]
        lo = filled[rows[:, None], j0]
        hi = filled[rows[:, None], j0 + 1]
        seq[:, :, 2:] = lo + f * (hi - lo)
        moving = r != 1.0
        if moving.any():  # past the farthest seen cell: a^m after m control steps
            last = C - 1 - np.argmax(known[:, ::-1, :], axis=1)  # (n, 2)
            seen = known.any(axis=1)
            for wheel, track, p in ((0, 0, pf), (1, 1, pf), (2, 0, pos), (3, 1, pos)):
                lk = last[:, track]
                beyond = moving[:, None] & seen[:, track, None] & (p > lk[:, None])
                if beyond.any():
                    m = (p - lk[:, None]) / r[:, None]
                    tail = filled[rows, lk, track][:, None] * self.a ** m
                    seq[:, :, wheel] = np.where(beyond, tail, seq[:, :, wheel])
        seq[:, 0, :] = road
        return seq


def _fill(vals: NDArray, known: NDArray, a: float) -> NDArray:
    """``vals (..., C)`` with the unknown entries filled: linearly between the known ones
    around them, the first known one before it, and ``a^m`` times the last known one ``m``
    cells past it (the random-walk prediction); 0 where nothing is known."""
    C = vals.shape[-1]
    idx = np.arange(C)
    prev = np.maximum.accumulate(np.where(known, idx, -1), axis=-1)
    nxt = np.flip(np.minimum.accumulate(np.flip(np.where(known, idx, C), -1), axis=-1), -1)
    pv = np.take_along_axis(vals, np.maximum(prev, 0), -1)
    nv = np.take_along_axis(vals, np.minimum(nxt, C - 1), -1)
    span = np.maximum(nxt - prev, 1)
    lin = pv + (nv - pv) * (idx - prev) / span
    tail = pv * a ** np.maximum(idx - prev, 0)
    out = np.where(prev < 0, nv, np.where(nxt >= C, tail, lin))
    out = np.where(known, vals, out)
    return np.where((prev < 0) & (nxt >= C), 0.0, out)
