"""Model-predictive control on the linear model, with OSQP: ``mpc_active``, ``mpc_semi_active``.

Every control period each bus solves, warm-started, the condensed quadratic program of a
horizon of ``N`` steps on the discrete model of :mod:`busuq.controllers.linear` (at the
design mass of :mod:`busuq.controllers.scheduling`):

    min_U  sum_{j<N} |z_j|^2 + x_N^T P x_N + 2 x_N^T s_N
    s.t.   x_{j+1} = A x_j + B u_j + E_0 r_j + E_1 r_{j+1},  x_0 = the observed state,
           |J q_j| <= d_max (j = 1..N)                  (the stroke, with a margin),
           active:      |u_j| <= F_max,
           semi-active: u_j between -(c_max - c_ref) d'_j and -(c_min - c_ref) d'_j,

with the stage cost ``z_j`` of :class:`~busuq.controllers.linear.LQDesign` (the same
weights as the LQR), the terminal cost its Riccati solution ``P`` and the value function's
linear term ``s_N`` of the road beyond the horizon (closed form), so that **without active
constraints the MPC is exactly the (preview) LQR it is built on**, for any horizon. The road
``r_j`` is the previewed one where known (:class:`~busuq.controllers.preview.RoadPreview`)
and the random-walk prediction beyond. Only the linear term ``q`` and the bounds change from
step to step (``P`` and ``A`` of the QP depend on the design mass only): one OSQP problem per
bus (Stellato et al. 2020, *OSQP: an operator splitting solver for quadratic programs*,
Math. Prog. Comp. 12), updated and warm-started from its last solution.

Semi-active: the plant's dampers are at ``c_ref = c_min`` and ``u`` is the damper force
beyond it; a damper can give ``-c d'`` with ``c`` in ``[c_min, c_max]``, a set that depends
on the sign of the future extension rate ``d'_j``. The convexification fixes ``d'_j``: the
measured rate for ``j = 0`` (exact: the applied step) and the rates the previous solution
predicted for ``j >= 1``; then the dissipativity constraint is a box on ``u_j``. The applied
coefficient is ``c = c_ref - u_0 / d'_0``, in the damping range by the constraint (the
solver's tolerance clipped), so the action only selects a coefficient, by construction.

Designed as built (``design_realism``, :mod:`busuq.controllers.realism`), the model's state
holds the actuator's lag and delay (:func:`~busuq.controllers.linear.discrete_model`), the
variables are the commands (the lag's inputs) and the bounds above apply to them; the
semi-active bounds so hold the command, not the lagged force, in the dissipative set.

Where the program is infeasible (a stroke bound the forces cannot keep) or the solver stops
without a solution, the step applies the (clipped) LQ law instead and counts it in
:attr:`MPC.fallback_steps`.
"""

from __future__ import annotations

from abc import abstractmethod
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from busuq.controllers.base import coefficient_action
from busuq.controllers.linear import LQDesign
from busuq.controllers.lq import (
    _CLIPPED_WEIGHTS,
    PreviewLQR,
    clipped_coefficients,
)
from busuq.controllers.scheduling import NOMINAL_MASS_KG
from busuq.utils.validation import check_count, check_number

__all__ = ["MPC", "ActiveMPC", "MPCDesign", "SemiActiveMPC"]


def _dense_csc(M: NDArray, upper: bool = False) -> sp.csc_matrix:
    """``M`` as CSC with every entry stored (upper triangle only if ``upper``), so the
    pattern does not depend on the values (OSQP updates keep the pattern)."""
    n, m = M.shape
    rows, cols = (np.triu_indices(n) if upper else np.indices((n, m)).reshape(2, -1))
    order = np.lexsort((rows, cols))
    rows, cols = rows[order], cols[order]
    indptr = np.r_[0, np.cumsum(np.bincount(cols, minlength=m))]
    return sp.csc_matrix((M[rows, cols], rows, indptr), shape=(n, m))


class MPCDesign:
    """The condensed QP of one design mass and horizon (see the module docstring).

    Variables ``V = U / F_scale`` ``(4 N,)``; objective ``1/2 V^T Pq V + q^T V``,
    ``q = Qx x0 + Qr R`` with ``R = [r_0; ...; r_M]`` the road sequence (``M >= N``, the
    last entry the tail of the random-walk model); deflections ``d = Dx x0 + Du V + Dr R``
    ``(4 N,)`` at ``j = 1..N``, rates likewise (``Rx, Ru, Rr``).

    Args:
        lq: the LQ design (model, cost, Riccati solution).
        horizon: ``N``, steps.
        force_scale_n: ``F_scale``, N.
    """

    def __init__(self, lq: LQDesign, horizon: int, force_scale_n: float) -> None:
        self.lq = lq
        self.N = N = horizon
        self.fs = float(force_scale_n)
        m = lq.model
        A, B = m.A, m.B
        nx = m.n_states
        self._sx = [np.eye(nx)]
        self._su = [np.zeros((nx, 4 * N))]
        for j in range(N):
            su = A @ self._su[-1]
            su[:, 4 * j:4 * j + 4] += B
            self._sx.append(A @ self._sx[-1])
            self._su.append(su)
        Cz, Dz = lq.Cz, lq.Dz
        H = self._su[N].T @ lq.P @ self._su[N]
        Fx = self._su[N].T @ lq.P @ self._sx[N]
        for j in range(N):
            zu = Cz @ self._su[j]
            zu[:, 4 * j:4 * j + 4] += Dz
            H += zu.T @ zu
            Fx += zu.T @ (Cz @ self._sx[j])
        fs = self.fs
        self.Pq = 2.0 * fs * fs * H
        self.Qx = 2.0 * fs * Fx
        Jq = m.jacobian
        self.Dx = np.vstack([Jq @ self._sx[j][:7] for j in range(1, N + 1)])
        self.Du = fs * np.vstack([Jq @ self._su[j][:7] for j in range(1, N + 1)])
        self.Rx = np.vstack([Jq @ self._sx[j][7:14] for j in range(1, N + 1)])
        self.Ru = fs * np.vstack([Jq @ self._su[j][7:14] for j in range(1, N + 1)])
        #: the constraint matrices: the forces (identity), and with the deflections
        self.A_box = sp.identity(4 * N, format="csc")
        self.A_full = _dense_csc(np.vstack([np.eye(4 * N), self.Du]))
        #: the inverse Hessian (the unconstrained optimum is ``-Pinv q``)
        self.Pinv = np.linalg.inv(self.Pq)
        self._road: dict[int, tuple[NDArray, NDArray, NDArray]] = {}

    @property
    def K(self) -> NDArray[np.float64]:
        """The LQ design's state feedback."""
        return self.lq.K

    @property
    def closed_loop_eigenvalues(self) -> NDArray[np.complex128]:
        return self.lq.closed_loop_eigenvalues

    def road_gains(self, n: int) -> NDArray[np.float64]:
        """The LQ design's preview gains (:meth:`LQDesign.road_gains`)."""
        return self.lq.road_gains(n)

    def road_terms(self, M: int) -> tuple[NDArray, NDArray, NDArray]:
        """``Qr (4N, 4(M+1))``, ``Dr``, ``Rr (4N, 4(M+1))`` for a road sequence to ``M``."""
        if M not in self._road:
            N, lq, m = self.N, self.lq, self.lq.model
            A, E0, E1, P = m.A, m.E0, m.E1, lq.P
            nr = 4 * (M + 1)
            nx = m.n_states
            sr = [np.zeros((nx, nr))]
            for j in range(N):
                s = A @ sr[-1]
                s[:, 4 * j:4 * j + 4] += E0
                s[:, 4 * j + 4:4 * j + 8] += E1
                sr.append(s)
            G0, G1 = lq.G[:, :4], lq.G[:, 4:]
            Fr = self._su[N].T @ P @ sr[N]
            # the value function's linear term of the road from r_N on (tail at r_M)
            S = lq.costate_gains(M - N)  # (M - N + 1, nx, 4)
            Ss = np.zeros((nx, nr))
            Ss[:, 4 * N:] = np.transpose(S, (1, 0, 2)).reshape(nx, -1)
            Fr += self._su[N].T @ Ss
            for j in range(N):
                zu = lq.Cz @ self._su[j]
                zu[:, 4 * j:4 * j + 4] += lq.Dz
                zr = lq.Cz @ sr[j]
                zr[:, 4 * j:4 * j + 4] += G0
                zr[:, 4 * j + 4:4 * j + 8] += G1
                Fr += zu.T @ zr
            Jq = m.jacobian
            Dr = np.vstack([Jq @ sr[j][:7] for j in range(1, N + 1)])
            Rr = np.vstack([Jq @ sr[j][7:14] for j in range(1, N + 1)])
            self._road[M] = (2.0 * self.fs * Fr, Dr, Rr)
        return self._road[M]


class MPC(PreviewLQR):
    """Receding-horizon control on the linear model with OSQP (module docstring).

    The base of :class:`ActiveMPC` and :class:`SemiActiveMPC`; a :class:`PreviewLQR` with the
    same design, whose law it equals where no constraint is active.

    Args:
        env: the env (full state; the preview of ``preview``).
        horizon: ``N``, control steps (the first ``N`` forces are the variables; default 20
            active, 5 semi-active: on seeds 100-163 with the 6 m look-ahead, 5 and 10 steps
            gave the same comfort, -43.9 %).
        deflection_limit_m: the bound on the predicted deflections, m (default 90 % of the
            env's ``stroke_limit_m``).
        eps: OSQP's absolute and relative tolerance (on forces scaled by ``F_max``).
        max_iter: OSQP's iteration limit per step.
        Others: as :class:`PreviewLQR` (``preview`` default ``"none"``).

    Attributes:
        steps: bus-steps controlled; ``qp_rows`` of them needed the solver (the
            unconstrained optimum violated a bound; elsewhere it is the solution);
            ``solves`` OSQP calls (a second one where the forces' bounds alone left a
            deflection bound violated).
        fallback_steps: bus-steps where the program was not solved and the LQ law was
            applied.
    """

    DEFAULT_HORIZON = 20

    def __init__(self, env: Any, mass_kg: float = NOMINAL_MASS_KG,
                 q_defl: float | None = None, q_tyre: float | None = None,
                 r_force: float | None = None, q_roll: float | None = None,
                 q_pitch: float | None = None, *, design_mass: str = "robust",
                 design_realism: str | None = None,
                 preview: str = "none", preview_distance_m: float | None = None,
                 preview_points: int | None = None, horizon: int | None = None,
                 deflection_limit_m: float | None = None,
                 eps: float = 1e-4, max_iter: int = 400) -> None:
        import osqp  # noqa: F401  (fail early if the solver is missing)

        self.horizon = check_count("horizon", self.DEFAULT_HORIZON if horizon is None
                                   else horizon, 1, 500)
        self.eps = check_number("eps", eps, "", 0.0, 1.0, lo_open=True)
        self.max_iter = check_count("max_iter", max_iter, 1)
        self._limit_arg = deflection_limit_m
        self.fallback_steps = 0
        self.solves = 0
        self.qp_rows = 0
        self.steps = 0
        self._solvers: list[Any] = []
        self._solver_design: list[Any] = []
        super().__init__(env, mass_kg, q_defl, q_tyre, r_force, q_roll, q_pitch,
                         design_mass=design_mass, design_realism=design_realism,
                         preview=preview, preview_distance_m=preview_distance_m,
                         preview_points=preview_points)
        stroke = self.settings.stroke_limit_m
        lim = 0.9 * stroke if deflection_limit_m is None else deflection_limit_m
        self.deflection_limit_m = check_number("deflection_limit_m", lim, "m", 0.0, stroke,
                                               lo_open=True)

    def _build(self, mass_kg: float) -> MPCDesign:
        return MPCDesign(self._stability_design(mass_kg), self.horizon, self.fmax)

    def _stability_design(self, mass_kg: float) -> LQDesign:
        # the LQ design the MPC equals where no constraint is active
        return LQDesign(self.design_model(mass_kg), self.weights,
                        self.settings.stroke_limit_m, self.fmax)

    # the LQ law of the design (PreviewLQR.forces reads .K and .road_gains)
    def _lq_forces(self, x: NDArray, road: NDArray, designs: list[MPCDesign]) -> NDArray:
        out = np.empty((x.shape[0], 4))
        for i, d in enumerate(designs):
            G = d.road_gains(road.shape[1] - 1)
            out[i] = -(d.K @ x[i]) - np.einsum("nc,nuc->u", road[i], G)
        return out

    def reset_rows(self, rows: NDArray[np.bool_]) -> None:
        super().reset_rows(rows)
        n = rows.shape[0]
        if len(self._solvers) != n:
            self._solvers = [[None, None] for _ in range(n)]
            self._solver_design = [[None, None] for _ in range(n)]
            self._rate_pred = np.zeros((n, self.horizon, 4))
        self._rate_pred[rows] = 0.0

    @abstractmethod
    def _force_bounds(self, obs: NDArray) -> tuple[NDArray, NDArray]:
        """``(n, 4N)`` lower and upper bounds of the scaled forces."""

    def _solver(self, i: int, d: MPCDesign, full: bool) -> Any:
        """Row ``i``'s OSQP problem (forces only, or with the deflection rows if ``full``),
        set up once and updated when the row's design changes."""
        import osqp

        slot = 1 if full else 0
        s = self._solvers[i][slot]
        if s is None or self._solver_design[i][slot] is not d:
            A = d.A_full if full else d.A_box
            nrow = A.shape[0]
            Pq = _dense_csc(d.Pq, upper=True)
            if s is None:
                s = osqp.OSQP()
                s.setup(Pq, np.zeros(Pq.shape[0]), A, -np.ones(nrow), np.ones(nrow),
                        verbose=False, eps_abs=self.eps, eps_rel=self.eps,
                        max_iter=self.max_iter, polishing=False, warm_starting=True)
                self._solvers[i][slot] = s
            else:
                s.update(Px=Pq.data, Ax=A.data)
            self._solver_design[i][slot] = d
        return s

    def problem(self, obs: NDArray) -> dict[str, Any]:
        """The programs of a batch of observations (one per row), without solving them.

        Returns:
            ``{"designs", "x" (n, n_states) (the design model's state), "R" (n, 4 (M + 1)),
            "M", "q" (n, 4N), "free" (n, 4N)
            (the deflections with zero forces), "lo", "hi" (n, 4N) (the scaled forces'
            bounds), "v" (n, 4N) (the unconstrained optimum), "deflection" (n, 4N) (its
            deflections)}``; the objective is ``1/2 v^T Pq v + q^T v`` with the design's
            ``Pq``, the deflections ``free + Du v``.
        """
        self.schedule.update(obs)
        n = obs.shape[0]
        if len(self._solvers) != n:
            self.reset_rows(np.ones(n, dtype=bool))
        shared = self.schedule.shared
        designs = [self.schedule.fixed] * n if shared else self.schedule.row_designs
        x = self.design_state(obs)
        road = self.preview.samples(obs)  # (n, M0 + 1, 4)
        self._step = (x, road)  # the realisation's prediction reads them
        N = self.horizon
        M = max(road.shape[1] - 1, N)
        if road.shape[1] - 1 < M:  # extend by the random-walk prediction
            k = np.arange(1, M - road.shape[1] + 2)
            ext = road[:, -1:, :] * (self.preview.a ** k)[None, :, None]
            road = np.concatenate([road, ext], axis=1)
        R = road.reshape(n, -1)
        lo_u, hi_u = self._force_bounds(obs)
        # the unconstrained optimum (the preview LQR's plan) and the free deflections, batched
        if shared:
            d = designs[0]
            Qr, Dr, Rr = d.road_terms(M)
            q = x @ d.Qx.T + R @ Qr.T
            free = x @ d.Dx.T + R @ Dr.T
            v = -(q @ d.Pinv.T)
            defl = free + v @ d.Du.T
        else:
            q = np.empty((n, 4 * N))
            free = np.empty((n, 4 * N))
            for i, d in enumerate(designs):
                Qr, Dr, _ = d.road_terms(M)
                q[i] = d.Qx @ x[i] + Qr @ R[i]
                free[i] = d.Dx @ x[i] + Dr @ R[i]
            v = np.stack([-(d.Pinv @ q[i]) for i, d in enumerate(designs)])
            defl = free + np.einsum("rij,rj->ri", np.stack([d.Du for d in designs]), v)
        return {"designs": designs, "x": x, "R": R, "M": M, "road": road, "q": q,
                "free": free, "lo": lo_u, "hi": hi_u, "v": v, "deflection": defl}

    def forces(self, obs: NDArray) -> NDArray:
        pb = self.problem(obs)
        designs, x, R, M, road = pb["designs"], pb["x"], pb["R"], pb["M"], pb["road"]
        q, free, lo_u, hi_u, v, defl = (pb[k] for k in ("q", "free", "lo", "hi", "v",
                                                        "deflection"))
        n, N = x.shape[0], self.horizon
        lim = self.deflection_limit_m
        ok = (np.all((v >= lo_u) & (v <= hi_u), axis=1)
              & np.all(np.abs(defl) <= lim, axis=1))
        fallback = np.zeros(n, dtype=bool)
        for i in np.flatnonzero(~ok):
            # the forces' bounds alone; then, if a deflection bound is violated, all of them
            d = designs[i]
            sol = None
            for full in (False, True):
                s = self._solver(i, d, full)
                lo = lo_u[i] if not full else np.r_[lo_u[i], -lim - free[i]]
                hi = hi_u[i] if not full else np.r_[hi_u[i], lim - free[i]]
                s.update(q=q[i], l=lo, u=hi)
                s.warm_start(x=np.clip(v[i], lo_u[i], hi_u[i]))
                res = s.solve(raise_error=False)
                self.solves += 1
                if res.info.status_val != 1:  # not OSQP_SOLVED
                    break
                if full or np.all(np.abs(free[i] + d.Du @ res.x) <= lim + self.eps):
                    sol = res.x
                    break
            if sol is None:
                fallback[i] = True
            else:
                v[i] = sol
        out = v[:, :4] * self.fmax
        #: the last plans ``(n, 4 N)`` (forces scaled by ``F_max``; the LQ law's rows where
        #: it fell back are not plans)
        self.plan = v
        #: ``(n,)`` the rows of the last step that fell back to the LQ law
        self.fell_back = fallback
        for i in range(n):
            if not fallback[i]:
                d = designs[i]
                self._rate_pred[i] = (d.Rx @ x[i] + d.Ru @ v[i]
                                      + d.road_terms(M)[2] @ R[i]).reshape(N, 4)
        if fallback.any():
            rows = np.flatnonzero(fallback)
            self.fallback_steps += rows.size
            out[rows] = self._lq_forces(x[rows], road[rows], [designs[i] for i in rows])
            self._rate_pred[rows] = 0.0
        self.qp_rows += int((~ok).sum())
        self.steps += n
        return out


class ActiveMPC(MPC):
    """MPC with the active actuators (``mpc_active``): ``|u_j| <= F_max``.

    Args: as :class:`MPC`.
    """

    action_mode = "active"
    DEFAULT_HORIZON = 20

    def _force_bounds(self, obs: NDArray) -> tuple[NDArray, NDArray]:
        n = obs.shape[0]
        return -np.ones((n, 4 * self.horizon)), np.ones((n, 4 * self.horizon))

    def actions(self, obs: NDArray) -> NDArray:
        return np.clip(self.forces(obs) / self.fmax, -1.0, 1.0)


class SemiActiveMPC(MPC):
    """MPC with the semi-active dampers (``mpc_semi_active``): the dissipativity
    constraint convexified on the measured and predicted extension rates (module docstring).

    Args: as :class:`MPC`.
    """

    action_mode = "semi_active"
    DEFAULT_WEIGHTS = _CLIPPED_WEIGHTS
    DEFAULT_HORIZON = 5

    def _damping(self) -> NDArray:
        return np.full(4, self.c_min)

    @property
    def reference_damping_n_s_per_m(self) -> float:
        return self.c_min

    def _force_bounds(self, obs: NDArray) -> tuple[NDArray, NDArray]:
        now = self.extension_rate(obs)[:, None, :]
        if self.tracker.n_states and self.horizon > 1:
            # with the damper's lag a command acts from the next instant on: the rates one
            # period later (the last plan's; the measured one where there is none)
            pred = self._rate_pred
            fresh = np.all(pred[:, 1] == 0.0, axis=1)[:, None, None]
            first = np.where(fresh, now, pred[:, 1:2])
            rate = np.concatenate([first, pred[:, 2:], pred[:, -1:]], axis=1)
        else:
            rate = np.concatenate([now, self._rate_pred[:, 1:]], axis=1)
        rate = rate.reshape(obs.shape[0], -1)
        span = (self.c_max - self.c_min) / self.fmax
        a = -span * rate  # the force at c_max beyond c_min; 0 at c_min
        return np.minimum(a, 0.0), np.maximum(a, 0.0)

    def coefficients(self, obs: NDArray) -> NDArray:
        """``(n, 4)`` damper coefficients, N s/m."""
        u = self.forces(obs)
        rate = self.realisation_rate(obs, u)
        desired = u - self.c_min * rate
        return clipped_coefficients(desired, rate, self.c_min, self.c_max)

    def actions(self, obs: NDArray) -> NDArray:
        return coefficient_action(self.coefficients(obs), self.c_min, self.c_max)
