"""The discrete-time linear bus model and the LQ designs the model-based controllers share.

**Model.** The 7-DOF linearisation of :func:`busuq.envs.linear.system_matrices` at a design
mass, ``M q'' + C q' + K q = B_r r + J^T F`` (``q = [z_s, theta_x, theta_y, z_t1..4]``,
``J`` the ``(4, 7)`` extension Jacobian, ``F`` the four forces along the extensions, ``r``
the road under the wheels), as ``x' = A_c x + B_c F + E_c r`` with ``x = [q, q']``. The
env holds each action for one control period ``dt`` (zero-order hold) and its road is
exactly linear between control instants, so the exact discretisation is

    x_{k+1} = A x_k + B u_k + E_0 r_k + E_1 r_{k+1},

``A = e^{A_c dt}``, ``B = int_0^dt e^{A_c s} ds B_c`` and ``E_0``, ``E_1`` the first-order
hold of the road (Franklin, Powell & Workman, *Digital Control of Dynamic Systems*, 3rd ed.,
1998, sec. 6.3.2), all from one matrix exponential of the augmented system
``[x, F, r, r']`` (Van Loan 1978).

**Actuator** (:func:`discrete_model` with ``actuator_time_constant_s = tau`` and
``actuator_delay_steps = d``): the applied value ``u_a`` (force, or the damper force beyond
the reference damping) follows the command through a first-order lag
``u_a' = (u_in - u_a) / tau`` after a FIFO of ``d`` control periods, ``u_in,k = u_{k-d}``,
as the env's actuator does. The model's state grows to ``x = [q, q', u_a (4, if tau > 0),
u_{k-d}, ..., u_{k-1} (4 d)]``: the plant and the lag from one matrix exponential of
``[x, u_a, u_in, r, r']`` over the period (``u_in`` held), so that at the control instants
``u_a,k+1 = u_in,k + (u_a,k - u_in,k) exp(-dt / tau)`` exactly, and the pending commands a
shift register. These states are deterministic given the commands: a controller tracks them
from its own past commands (:class:`ActuatorTracker`). ``tau = 0`` and ``d = 0`` is the
model above, the same arrays.

**Cost.** Per step, the outputs the step produces (what the env's ``info`` reports after
it): the body accelerations as the env measures them, the mean over the period
``(q'_{k+1} - q'_k) / dt`` (heave, ``sqrt(q_roll) r_x`` roll, ``sqrt(q_pitch) r_y`` pitch,
``r_x``, ``r_y`` the gyration radii), the relative deflections
``sqrt(q_defl) J q_{k+1} / stroke``, the relative dynamic tyre loads
``sqrt(q_tyre) k_t (z_t - r)_{k+1} / F_t0`` and the force (the command)
``sqrt(r_force) u_k / F_scale``:
``z_k = C_z x_k + D_z u_k + G_0 r_k + G_1 r_{k+1}``, ``J = sum_k |z_k|^2``.

**Road.** A road channel whose future is unknown is modelled as a slowly leaking random
walk ``r_{k+1} = a r_k + w_k``, ``a = exp(-leak dt)`` (leak 1 rad/s: the road modes are
stable, so every Riccati equation has its stabilising solution); a previewed channel is
known up to its last preview sample and follows that model beyond it.

**LQ with preview, closed form** (:class:`LQDesign`). With the disturbance pair
``e_k = [r_k; r_{k+1}]`` known ahead, the optimal control is (Tomizuka 1975, *Optimal
continuous finite preview problem*, IEEE TAC 20; the discrete form as in Tomizuka &
Rosenthal 1979, J. Dyn. Sys. Meas. Control 101)

    u_k = -K x_k - sum_{j>=0} Y_j e_{k+j},   Y_0 = H^-1 (B^T P E + D_z^T G),
    Y_j = H^-1 B^T (A_cl^T)^(j-1) M_x  (j >= 1),

with ``P`` the stabilising solution of the discrete Riccati equation of ``(A, B, C_z, D_z)``,
``H = D_z^T D_z + B^T P B``, ``K = H^-1 (B^T P A + D_z^T C_z)``, ``A_cl = A - B K``,
``E = [E_0, E_1]``, ``G = [G_0, G_1]`` and ``M_x = (C_z - D_z K)^T G + A_cl^T P E``; the
value function is ``x^T P x + 2 x^T s_k + c`` with ``s_k = sum_j (A_cl^T)^j M_x e_{k+j}``.
With the future road replaced by its conditional mean (certainty equivalence, exact for this
linear-quadratic problem with additive noise), a channel known up to sample ``N`` has the
gains ``G_n`` on ``r_{k+n}`` for ``n < N`` and the geometric tail
``sum_{m>=0} a^m G_{N+m}`` on ``r_{k+N}``, in closed form through
``(I - a A_cl^T)^-1``. With no preview (``N = 0``) this is the LQR of the plant with the
random-walk road as a state (the augmented-state design); the tests check the closed form
against the augmented-state Riccati solution with a shift register of preview samples.

**Kalman filter** (:func:`kalman_filter`): the env's sensors (all 20, or a subset) as a
linear output of ``xi_k = [q_k, q'_k, r_k, q'_{k-1}]`` (accelerations are velocity changes
over the period, as the env defines them), the road as a random-walk disturbance state,
the actuator states and the command as known inputs, steady-state gain from the filter
Riccati equation; modulo the rigid shift of bus and road together, which no sensor sees.

**Closed loop** (:func:`state_feedback_closed_loop`, :func:`lqg_closed_loop`): the linear
closed loop of a design on a plant at another mass (a gain designed at one mass runs on
every bus of the fleet), whose spectral radius says whether the design is stable there.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from busuq.utils.validation import check_count, check_number

__all__ = ["ROAD_LEAK_RAD_PER_S", "ActuatorTracker", "DiscreteModel", "KalmanFilter",
           "LQDesign", "LQWeights", "discrete_model", "filter_model", "kalman_filter",
           "lqg_closed_loop", "rigid_shift", "sensor_map", "spectral_radius",
           "state_feedback_closed_loop"]

#: Leak rate of the random-walk road model, rad/s (``r' = -leak r + w``).
ROAD_LEAK_RAD_PER_S = 1.0


@dataclass(frozen=True)
class DiscreteModel:
    """``x_{k+1} = A x_k + B u_k + E0 r_k + E1 r_{k+1}`` at one mass (see the module).

    State ``x = [q (7), q' (7)]`` from the static equilibrium, then the actuator's states
    (:attr:`n_actuator_states`: the applied forces if the lag is modelled, then the pending
    commands, oldest first), ``u`` the four commanded forces along the extensions, N, ``r``
    the road heights under FL, FR, RL, RR, m.
    """

    A: NDArray[np.float64]
    B: NDArray[np.float64]
    E0: NDArray[np.float64]
    E1: NDArray[np.float64]
    dt_s: float
    mass_kg: float
    damping_n_s_per_m: NDArray[np.float64]
    """The plant's damper coefficients (in the model, not controlled), N s/m."""
    jacobian: NDArray[np.float64]
    """``(4, 7)``: extension of each suspension per DOF."""
    tyre_stiffness_n_per_m: NDArray[np.float64]
    static_tyre_load_n: NDArray[np.float64]
    gyration_radii_m: tuple[float, float]
    """Roll and pitch gyration radii, m."""
    actuator_time_constant_s: float = 0.0
    """``tau`` of the actuator's first-order lag, s (0: the command is applied at once)."""
    actuator_delay_steps: int = 0
    """``d``, control periods between a command and the lag's input."""

    @property
    def road_leak(self) -> float:
        """``a = exp(-leak dt)`` of the random-walk road model."""
        return float(np.exp(-ROAD_LEAK_RAD_PER_S * self.dt_s))

    @property
    def n_states(self) -> int:
        """The state's length, ``14 + n_actuator_states``."""
        return int(self.A.shape[0])

    @property
    def n_actuator_states(self) -> int:
        """``4`` (the applied force, if ``tau > 0``) ``+ 4 d`` (the pending commands)."""
        return self.n_states - 14

    @property
    def lag_factor(self) -> float:
        """``exp(-dt / tau)`` (0 without a lag)."""
        tau = self.actuator_time_constant_s
        return float(np.exp(-self.dt_s / tau)) if tau > 0 else 0.0


def discrete_model(params: Any, mass_kg: float, dt_s: float,
                   damping_n_s_per_m: NDArray | None = None, *,
                   actuator_time_constant_s: float = 0.0,
                   actuator_delay_steps: int = 0) -> DiscreteModel:
    """The exact ZOH / first-order-hold discretisation of the linear bus at ``mass_kg``.

    Args:
        params: :class:`busuq.envs.params.BusParams` (no orifice reservoirs).
        mass_kg: design sprung mass, kg.
        dt_s: control period, s.
        damping_n_s_per_m: the plant's dampers (4,), N s/m (default the parameters').
        actuator_time_constant_s: the actuator's lag ``tau``, s (0: none).
        actuator_delay_steps: the actuator's transport delay ``d``, control periods.

    Raises:
        ValueError: a bus with orifice reservoirs (their gas states are not observed), or
            a bad lag or delay.
    """
    from busuq.envs.linear import system_matrices
    from busuq.envs.mjcf import corner_geometry, has_reservoir, tyre_preload

    if has_reservoir(params):
        raise ValueError("the model-based controllers need a bus without orifice reservoirs "
                         "(their gas states are neither observed nor modelled)")
    dt = check_number("dt_s", dt_s, "s", 0.0, 1.0, lo_open=True)
    tau = check_number("actuator_time_constant_s", actuator_time_constant_s, "s", 0.0, 0.5)
    delay = check_count("actuator_delay_steps", actuator_delay_steps, 0, 20)
    M, C, K, Br = system_matrices(params, mass_kg, damping_n_s_per_m=damping_n_s_per_m)
    M, C, K = M[0], C[0], K[0]
    xs, ys = corner_geometry(params)
    J = np.zeros((4, 7))
    J[:, 0], J[:, 1], J[:, 2] = 1.0, ys, xs
    J[np.arange(4), 3 + np.arange(4)] = -1.0
    minv = np.linalg.inv(M)
    # augmented [x (14), F (4), r (4), r' (4)]: F and r' constant over the period
    X = np.zeros((26, 26))
    X[0:7, 7:14] = np.eye(7)
    X[7:14, 0:7] = -minv @ K
    X[7:14, 7:14] = -minv @ C
    X[7:14, 14:18] = minv @ J.T
    X[7:14, 18:22] = minv @ Br
    X[18:22, 22:26] = np.eye(4)
    Phi = scipy.linalg.expm(X * dt)
    Gs = Phi[:14, 22:26]
    kt = np.array([params.front.tyre.stiffness_n_per_m] * 2
                  + [params.rear.tyre.stiffness_n_per_m] * 2)
    c = (np.array([params.front.damper.damping_n_s_per_m] * 2
                  + [params.rear.damper.damping_n_s_per_m] * 2)
         if damping_n_s_per_m is None
         else np.broadcast_to(np.asarray(damping_n_s_per_m, float), (4,)).copy())
    model = DiscreteModel(
        A=Phi[:14, :14], B=Phi[:14, 14:18], E0=Phi[:14, 18:22] - Gs / dt, E1=Gs / dt,
        dt_s=dt, mass_kg=float(mass_kg), damping_n_s_per_m=c, jacobian=J,
        tyre_stiffness_n_per_m=kt, static_tyre_load_n=np.asarray(tyre_preload(params, mass_kg)),
        gyration_radii_m=(params.body.roll_gyration_radius_m,
                          params.body.pitch_gyration_radius_m))
    if tau == 0.0 and delay == 0:
        return model
    return _with_actuator(model, X, tau, delay)


def _with_actuator(model: DiscreteModel, X: NDArray, tau: float, delay: int) -> DiscreteModel:
    """``model`` with the actuator's lag and delay as states (the module docstring).

    ``X`` is the plant's augmented generator ``[x, F, r, r']`` of :func:`discrete_model`;
    with a lag the force is the lag's state ``u_a`` and the held input ``u_in`` drives it.
    """
    dt = model.dt_s
    if tau > 0.0:  # [x (14), u_a (4), u_in (4), r (4), r' (4)]
        Y = np.zeros((30, 30))
        Y[:14, :18] = X[:14, :18]
        Y[:14, 22:30] = X[:14, 18:26]
        Y[14:18, 14:18] = -np.eye(4) / tau
        Y[14:18, 18:22] = np.eye(4) / tau
        Y[22:26, 26:30] = np.eye(4)
        Phi = scipy.linalg.expm(Y * dt)
        Gs = Phi[:14, 26:30]
        Ax, Ax_a, Bx = Phi[:14, :14], Phi[:14, 14:18], Phi[:14, 18:22]
        A_aa, B_a = Phi[14:18, 14:18], Phi[14:18, 18:22]
        E0, E1 = Phi[:14, 22:26] - Gs / dt, Gs / dt
        na = 4
    else:
        Ax, Bx, E0, E1 = model.A, model.B, model.E0, model.E1
        na = 0
    n = 14 + na + 4 * delay
    A = np.zeros((n, n))
    B = np.zeros((n, 4))
    A[:14, :14] = Ax
    if na:
        A[:14, 14:18] = Ax_a
        A[14:18, 14:18] = A_aa
    # the lag's input: the oldest pending command, or the command itself
    if delay:
        p0 = 14 + na
        A[:14, p0:p0 + 4] = Bx
        if na:
            A[14:18, p0:p0 + 4] = B_a
        for j in range(delay - 1):
            i = p0 + 4 * j
            A[i:i + 4, i + 4:i + 8] = np.eye(4)
        B[n - 4:] = np.eye(4)
    else:
        B[:14] = Bx
        B[14:18] = B_a
    pad = np.zeros((n - 14, 4))
    return DiscreteModel(
        A=A, B=B, E0=np.vstack([E0, pad]), E1=np.vstack([E1, pad]), dt_s=dt,
        mass_kg=model.mass_kg, damping_n_s_per_m=model.damping_n_s_per_m,
        jacobian=model.jacobian, tyre_stiffness_n_per_m=model.tyre_stiffness_n_per_m,
        static_tyre_load_n=model.static_tyre_load_n, gyration_radii_m=model.gyration_radii_m,
        actuator_time_constant_s=tau, actuator_delay_steps=delay)


class ActuatorTracker:
    """The actuator's states of each row, tracked from the commands it was given.

    The actuator states of :class:`DiscreteModel` (the applied value if the lag is
    modelled, then the pending commands, oldest first) are a deterministic function of the
    commands: ``u_a,k+1 = u_in,k + (u_a,k - u_in,k) exp(-dt / tau)`` with ``u_in,k`` the
    command ``d`` periods old, as the env's actuator. A new episode starts at the rest
    command (the env's FIFO and lag start there).

    Args:
        time_constant_s: the lag ``tau``, s (0: none).
        delay_steps: the delay ``d``, control periods.
        dt_s: the control period, s.
        rest: the rest command, scalar or ``(4,)`` (the env's
            :func:`busuq.envs.episode.rest_command`: 0 N for the active force, the bus's
            passive coefficients for the dampers), in the units of the commands.

    Attributes:
        state: ``(n, n_states)``: ``[u_a (4, if tau > 0), u_{k-d}, ..., u_{k-1} (4 d)]``.
    """

    def __init__(self, time_constant_s: float, delay_steps: int, dt_s: float,
                 rest: float | NDArray = 0.0) -> None:
        self.tau = float(time_constant_s)
        self.delay = int(delay_steps)
        self.lam = float(np.exp(-dt_s / self.tau)) if self.tau > 0 else 0.0
        self.rest = np.broadcast_to(np.asarray(rest, float), (4,)).copy()
        self.n_states = 4 * (self.tau > 0) + 4 * self.delay
        self.state = np.zeros((0, self.n_states))

    def reset_rows(self, rows: NDArray[np.bool_]) -> None:
        """Rows ``(n,)`` that start an episode: their actuator at the rest command."""
        at_rest = np.tile(self.rest, self.n_states // 4)
        if self.state.shape[0] != rows.shape[0]:
            self.state = np.tile(at_rest, (rows.shape[0], 1))
        else:
            self.state[rows] = at_rest

    def advance(self, command: NDArray) -> None:
        """One control period with the commands ``(n, 4)`` that were sent."""
        st = self.state.copy()
        i = 4 * (self.tau > 0)
        u_in = self.state[:, i:i + 4] if self.delay else command
        if self.tau > 0:
            st[:, :4] = u_in + (self.state[:, :4] - u_in) * self.lam
        if self.delay:
            st[:, i:-4] = self.state[:, i + 4:]
            st[:, -4:] = command
        self.state = st


@dataclass(frozen=True)
class LQWeights:
    """Cost weights of the LQ designs (dimensionless; see the module docstring).

    Attributes:
        q_roll, q_pitch: roll and pitch acceleration (times the gyration radius) relative
            to heave.
        q_defl: relative deflection ``d / stroke``.
        q_tyre: relative dynamic tyre load ``F_d / F_t0``.
        r_force: force ``u / F_scale`` (> 0).
    """

    q_roll: float = 0.1
    q_pitch: float = 0.1
    q_defl: float = 0.3
    q_tyre: float = 1.0
    r_force: float = 0.002

    def __post_init__(self) -> None:
        inf = float("inf")
        for name in ("q_roll", "q_pitch", "q_defl", "q_tyre"):
            check_number(name, getattr(self, name), "", 0.0, inf, hi_open=True)
        check_number("r_force", self.r_force, "", 0.0, inf, lo_open=True, hi_open=True)


def cost_outputs(model: DiscreteModel, weights: LQWeights, stroke_m: float,
                 force_scale_n: float) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """``C_z, D_z, G_0, G_1`` of the stage cost ``z_k = C_z x_k + D_z u_k + G_0 r_k +
    G_1 r_{k+1}`` (rows: 3 body accelerations, 4 deflections, 4 tyre loads, 4 forces)."""
    A, B, E0, E1, dt = model.A, model.B, model.E0, model.E1, model.dt_s
    n = model.n_states
    rx, ry = model.gyration_radii_m
    wa = np.diag([1.0, np.sqrt(weights.q_roll) * rx, np.sqrt(weights.q_pitch) * ry])
    # mean body accelerations over the step: (q'_{k+1} - q'_k) / dt
    acc_x = (A[7:10] - np.eye(n)[7:10]) / dt
    rows_x = [wa @ acc_x]
    rows_u = [wa @ B[7:10] / dt]
    rows_0 = [wa @ E0[7:10] / dt]
    rows_1 = [wa @ E1[7:10] / dt]
    # deflections and tyre loads at the end of the step (x_{k+1} = A x + B u + E0 r0 + E1 r1)
    sd = np.sqrt(weights.q_defl) * model.jacobian / stroke_m  # (4, 7) on q
    st = np.sqrt(weights.q_tyre) * model.tyre_stiffness_n_per_m / model.static_tyre_load_n
    qmap = np.vstack([sd, np.eye(7)[3:] * st[:, None]])  # (8, 7) on q_{k+1}
    rows_x.append(qmap @ A[:7])
    rows_u.append(qmap @ B[:7])
    rows_0.append(qmap @ E0[:7])
    rows_1.append(qmap @ E1[:7] - np.vstack([np.zeros((4, 4)), np.diag(st)]))
    rf = np.sqrt(weights.r_force) / force_scale_n
    rows_x.append(np.zeros((4, n)))
    rows_u.append(rf * np.eye(4))
    rows_0.append(np.zeros((4, 4)))
    rows_1.append(np.zeros((4, 4)))
    return np.vstack(rows_x), np.vstack(rows_u), np.vstack(rows_0), np.vstack(rows_1)


class LQDesign:
    """The LQ controller of a :class:`DiscreteModel`: feedback and preview gains.

    Args:
        model: the discrete model at the design mass.
        weights: the cost weights.
        stroke_m: the stroke limit normalising the deflections, m.
        force_scale_n: the force normalising ``r_force``, N.

    Attributes:
        K: ``(4, n)`` state feedback (``u = -K x - ...``; ``n`` the model's states, 14
            without an actuator model).
        P: ``(n, n)`` the stabilising Riccati solution.
        H: ``(4, 4)`` ``D_z^T D_z + B^T P B``.
        closed_loop_eigenvalues: eigenvalues of ``A - B K`` (inside the unit circle).
    """

    def __init__(self, model: DiscreteModel, weights: LQWeights, stroke_m: float,
                 force_scale_n: float) -> None:
        self.model = model
        self.weights = weights
        self.a = model.road_leak
        Cz, Dz, G0, G1 = cost_outputs(model, weights, stroke_m, force_scale_n)
        self.Cz, self.Dz, self.G = Cz, Dz, np.hstack([G0, G1])
        A, B = model.A, model.B
        R = Dz.T @ Dz
        P = scipy.linalg.solve_discrete_are(A, B, Cz.T @ Cz, R, s=Cz.T @ Dz)
        H = R + B.T @ P @ B
        self.P, self.H = P, H
        self.K = np.linalg.solve(H, B.T @ P @ A + Dz.T @ Cz)
        self.Acl = A - B @ self.K
        self.closed_loop_eigenvalues = np.linalg.eigvals(self.Acl)
        if np.max(np.abs(self.closed_loop_eigenvalues)) >= 1.0:  # pragma: no cover
            raise ValueError("the LQ design is not stabilising (check the weights)")
        E = np.hstack([model.E0, model.E1])
        self.Kff = np.linalg.solve(H, B.T @ P @ E + Dz.T @ self.G)
        self.Mx = (Cz - Dz @ self.K).T @ self.G + self.Acl.T @ P @ E  # (n, 8)
        self.Lf = np.linalg.solve(H, B.T)  # (4, n)
        self.W = np.linalg.inv(np.eye(A.shape[0]) - self.a * self.Acl.T)
        self._phi: list[NDArray] = [self.Mx]  # (A_cl^T)^j M_x
        self._psi: list[NDArray] = [self.W @ self.Mx]  # (A_cl^T)^j W M_x
        self._cache: dict[tuple[str, int], NDArray] = {}

    def _powers(self, n: int) -> tuple[list[NDArray], list[NDArray]]:
        at = self.Acl.T
        while len(self._phi) <= n:
            self._phi.append(_flush(at @ self._phi[-1], self._phi[0]))
            self._psi.append(_flush(at @ self._psi[-1], self._psi[0]))
        return self._phi, self._psi

    def _per_road(self, Y: NDArray, TY: NDArray) -> NDArray:
        """Coefficients on ``r_{k+n}`` (n = 0..N, the last the tail) from those on
        ``e_{k+j} = [r_{k+j}; r_{k+j+1}]`` (``Y``) and their tails (``TY``)."""
        n = Y.shape[0] - 1
        out = Y[..., :4].copy()
        out[1:] += Y[:-1, :, 4:]
        out[n] = TY[n, :, :4] + (TY[n - 1, :, 4:] if n else self.a * TY[0, :, 4:])
        return out

    def road_gains(self, n: int) -> NDArray[np.float64]:
        """``(n + 1, 4, 4)``: ``u_k = -K x_k - sum_j G[j] r_{k+j}``, ``G[j]`` (force, channel)
        for the road ``j`` steps ahead (``G[n]`` the tail: the road beyond ``k + n`` follows
        the random walk from ``r_{k+n}``). ``n = 0``: the LQR's gain on the road now."""
        key = ("u", n)
        if key not in self._cache:
            phi, psi = self._powers(n)
            Y = np.empty((n + 1, 4, 8))
            TY = np.empty((n + 1, 4, 8))
            Y[0] = self.Kff
            TY[0] = self.Kff + self.a * (self.Lf @ psi[0])
            for j in range(1, n + 1):
                Y[j] = self.Lf @ phi[j - 1]
                TY[j] = self.Lf @ psi[j - 1]
            self._cache[key] = self._per_road(Y, TY)
        return self._cache[key]

    def costate_gains(self, n: int) -> NDArray[np.float64]:
        """``(n + 1, n_states, 4)``: the value function's linear term ``s_k = sum_j S[j] r_{k+j}``
        (``V_k(x) = x^T P x + 2 x^T s_k + const``; ``S[n]`` the tail)."""
        key = ("s", n)
        if key not in self._cache:
            phi, psi = self._powers(n)
            self._cache[key] = self._per_road(np.stack(phi[:n + 1]), np.stack(psi[:n + 1]))
        return self._cache[key]


def _flush(x: NDArray, ref: NDArray) -> NDArray:
    """``x`` with the entries below ``1e-16`` of ``ref``'s largest set to 0: the decaying
    powers of ``A_cl^T`` would otherwise reach subnormal numbers, on which every later
    product is a hundred times slower, for a contribution below the rounding of a sum."""
    x[np.abs(x) < 1e-16 * np.abs(ref).max()] = 0.0
    return x


@dataclass(frozen=True)
class KalmanFilter:
    """Steady-state Kalman filter of the bus modulo the rigid shift (see
    :func:`kalman_filter`), in coordinates ``z`` (22) of ``xi = T z``,
    ``xi = [x (14), r (4), q'_prev (7)]``.

    Predict ``z_{k+1|k} = F z_{k|k} + Bf v_k`` with the known inputs ``v_k = [s_k, u_k]``
    (the actuator's states ``s`` of the model, none without an actuator model, and the
    command); correct ``z_{k|k} = z_{k|k-1} + L (y_k - Cy z_{k|k-1})`` with the sensors
    ``y_k`` of :attr:`channels` (indices into the 20 of :func:`sensor_map`).
    """

    F: NDArray[np.float64]
    Bf: NDArray[np.float64]
    Cy: NDArray[np.float64]
    L: NDArray[np.float64]
    T: NDArray[np.float64]
    """``(25, 22)``: ``xi = T z``, the state whose estimated road has no plane component."""
    channels: NDArray[np.int_]
    """The sensors used, indices into the 20 (all 20 unless chosen)."""
    covariance: NDArray[np.float64]
    """``(22, 22)``: the steady-state covariance of the prediction ``z_{k|k-1}``."""
    process_noise: NDArray[np.float64]
    """``(22, 22)``: the process noise's covariance per step, in ``z``."""
    sensor_noise: NDArray[np.float64]
    """``(channels, channels)``: the sensor noise's covariance."""


def rigid_shift(corner_jacobian: NDArray) -> NDArray[np.float64]:
    """``(25, 3)``: the rigid shifts of ``xi = [q, q', r, q'_prev]`` (the body, the wheels
    and the road under them moved together by a plane: heave, roll, pitch), which change no
    force and no sensor."""
    Jb = np.asarray(corner_jacobian, float)
    S = np.zeros((25, 3))
    S[0:3] = np.eye(3)
    S[3:7] = Jb
    S[14:18] = Jb
    return S


def sensor_map(model: DiscreteModel, corner_jacobian: NDArray) -> NDArray[np.float64]:
    """``(20, 25)``: the env's 20 sensors as ``Cy xi`` (``xi = [q, q', r, q'_prev]``).

    Rows: body accelerations at the mounts (mean over the last period), deflections,
    deflection rates, wheel accelerations (mean), body velocities at the mounts; the order of
    :data:`busuq.envs.episode_reference.SENSOR_OBSERVATIONS`.
    """
    dt, J, Jb = model.dt_s, model.jacobian, np.asarray(corner_jacobian, float)
    Cy = np.zeros((20, 25))
    Cy[0:4, 7:10] = Jb / dt
    Cy[0:4, 18:21] = -Jb / dt
    Cy[4:8, 0:7] = J
    Cy[8:12, 7:14] = J
    Cy[12:16, 10:14] = np.eye(4) / dt
    Cy[12:16, 21:25] = -np.eye(4) / dt
    Cy[16:20, 7:10] = Jb
    return Cy


def filter_model(model: DiscreteModel, road_leak: float | None = None
                 ) -> tuple[NDArray, NDArray]:
    """``F (25, 25)``, ``Bf (25, n_actuator_states + 4)`` on ``xi = [x, r, q'_prev]``: the
    plant's rows of the model, the road the random walk ``r_{k+1} = a r_k + w_k``
    (``a = road_leak``, default the model's), ``q'_prev`` the last ``q'``."""
    a = model.road_leak if road_leak is None else float(road_leak)
    F = np.zeros((25, 25))
    F[:14, :14] = model.A[:14, :14]
    F[:14, 14:18] = model.E0[:14] + a * model.E1[:14]
    F[14:18, 14:18] = a * np.eye(4)
    F[18:25, 7:14] = np.eye(7)
    Bf = np.zeros((25, model.n_actuator_states + 4))
    Bf[:14] = np.hstack([model.A[:14, 14:], model.B[:14]])
    return F, Bf


def kalman_filter(model: DiscreteModel, corner_jacobian: NDArray, *, road_rate_std_mps: float,
                  accel_noise_std_mps2: float, sensor_std: NDArray,
                  channels: NDArray | None = None) -> KalmanFilter:
    """The steady-state Kalman filter of the env's sensors on the linear model.

    The sensors (accelerations, velocities, deflections and their rates) say nothing about
    how high the bus and the road under it stand together over a datum: a rigid shift of
    body, wheels and road (:func:`rigid_shift`) changes no sensor. A filter on ``xi``
    keeps three modes of it that decay only through the road model's leak, 0.99998 per
    10 ms; the filter here estimates ``xi`` modulo those shifts, in coordinates ``z`` of
    the subspace where the estimated road has no plane component (``xi = T z``): the road
    is a pure random walk in the filter (``a = 1``, so the shifts are an invariant
    subspace), the quotient system is observable and every mode of the filter's error
    decays. The controller acts on ``T z``, the state relative to the road's own plane.

    Process noise: the road's random-walk increment ``w_k`` with std ``road_rate_std_mps *
    dt`` per wheel, and a white generalised acceleration error (the model's mismatch: the
    nonlinear springs, the mass) with std ``accel_noise_std_mps2`` entering the velocities as
    ``dt`` times it. Measurement noise: independent, std ``sensor_std`` (one per channel).

    Args:
        model: the design model (with the actuator's states, which are known inputs).
        corner_jacobian: ``(4, 3)`` body heave, roll, pitch to the corners' heights.
        road_rate_std_mps, accel_noise_std_mps2: the process noise (above).
        sensor_std: the sensors' noise std, one per channel.
        channels: the sensors used (indices into the 20 of :func:`sensor_map`; default all).
    """
    dt = model.dt_s
    F, Bf = filter_model(model, road_leak=1.0)
    S = rigid_shift(corner_jacobian)
    Pr = np.zeros((3, 25))  # the plane fitted to the road
    Pr[:, 14:18] = np.linalg.pinv(np.asarray(corner_jacobian, float))
    T = scipy.linalg.null_space(Pr)  # (25, 22), orthonormal
    Proj = np.eye(25) - S @ Pr  # onto T's span along the shifts
    # noise inputs: road increments (4), generalised accelerations (7)
    Gw = np.zeros((25, 11))
    Gw[:14, :4] = model.E1[:14]
    Gw[14:18, :4] = np.eye(4)
    Gw[7:14, 4:11] = dt * np.eye(7)
    Qw = np.diag(np.r_[np.full(4, (road_rate_std_mps * dt) ** 2),
                       np.full(7, accel_noise_std_mps2 ** 2)])
    ch = np.arange(20) if channels is None else np.asarray(channels, int)
    Cy = sensor_map(model, corner_jacobian)[ch] @ T
    Rv = np.diag(np.asarray(sensor_std, float) ** 2)
    if Rv.shape != (ch.size, ch.size):
        raise ValueError(f"sensor_std has {Rv.shape[0]} values for {ch.size} channels")
    Fz = T.T @ Proj @ F @ T
    Gz = T.T @ Proj @ Gw
    Qz = Gz @ Qw @ Gz.T
    # the filter Riccati equation is the control one of the dual system
    Pp = scipy.linalg.solve_discrete_are(Fz.T, Cy.T, Qz, Rv)
    L = Pp @ Cy.T @ np.linalg.inv(Cy @ Pp @ Cy.T + Rv)
    return KalmanFilter(F=Fz, Bf=T.T @ Proj @ Bf, Cy=Cy, L=L, T=T, channels=ch,
                        covariance=Pp, process_noise=Qz, sensor_noise=Rv)


def spectral_radius(M: NDArray) -> float:
    """The largest ``|eigenvalue|`` of ``M``."""
    return float(np.max(np.abs(np.linalg.eigvals(M))))


def state_feedback_closed_loop(plant: DiscreteModel, K: NDArray) -> NDArray[np.float64]:
    """``A - B K`` of ``plant`` under ``u = -K x`` (the road, exogenous, left out).

    ``K`` ``(4, m)`` acts on the first ``m <= n`` states of the plant (a design without the
    actuator's states on a plant with them: those states are not fed back).
    """
    Kp = np.zeros((4, plant.n_states))
    Kp[:, :K.shape[1]] = K
    return plant.A - plant.B @ Kp


def lqg_closed_loop(plant: DiscreteModel, kf: KalmanFilter, K: NDArray,
                    road_gain: NDArray, corner_jacobian: NDArray) -> NDArray[np.float64]:
    """The closed loop of an LQG (``kf`` and the gains of its design) on ``plant``.

    The controller: ``z_post = z + L (y - Cy z)``, ``u = -K [(T z_post)[:14], s] -
    road_gain (T z_post)[14:18]``, ``z_next = F z_post + Bf [s, u]``, with the actuator's
    states ``s`` tracked from the commands (the plant's own: they are deterministic). The
    plant: ``[x, q'_prev, s]`` of ``plant`` with its sensors ``y``; the road, exogenous, is
    left out. State of the loop ``[x (14), q'_prev (7), s (n_s), z (22)]``.

    Args:
        K: ``(4, 14 + n_d)`` the state feedback of the design (``n_d`` the design's
            actuator states, the first of the plant's ``n_s``).
        road_gain: ``(4, 4)`` the gain on the road now.
    """
    keep = np.r_[0:14, 18:25]  # the plant's xi without the road
    Fp, Bp = filter_model(plant)
    Fp, Bp = Fp[np.ix_(keep, keep)], Bp[keep]
    ns = plant.n_actuator_states
    As, Bs = plant.A[14:, 14:], plant.B[14:]
    nd = kf.Bf.shape[1] - 4
    nz = kf.F.shape[0]
    Cy = sensor_map(plant, corner_jacobian)[kf.channels][:, keep]
    n = 21 + ns + nz
    Kxi = np.zeros((4, 25))
    Kxi[:, :14] = K[:, :14]
    Kxi[:, 14:18] = road_gain
    Kz = Kxi @ kf.T
    Ks = np.zeros((4, ns))
    Ks[:, :nd] = K[:, 14:]
    # z_post = L Cy p + (I - L Cy_z) z;  u = -Kz z_post - Ks s
    post = np.hstack([kf.L @ Cy, np.zeros((nz, ns)), np.eye(nz) - kf.L @ kf.Cy])  # (nz, n)
    Ku = -Kz @ post
    Ku[:, 21:21 + ns] -= Ks
    M = np.zeros((n, n))
    M[:21, :21] = Fp
    M[:21, 21:21 + ns] = Bp[:, :ns]
    M[:21] += Bp[:, ns:] @ Ku
    M[21:21 + ns, 21:21 + ns] = As
    M[21:21 + ns] += Bs @ Ku
    Sd = np.zeros((nd, n))
    Sd[:, 21:21 + nd] = np.eye(nd)
    M[21 + ns:] = kf.F @ post + kf.Bf[:, :nd] @ Sd + kf.Bf[:, nd:] @ Ku
    return M
