"""Linearisation of the 7-DOF bus about its static equilibrium: modes and FRFs.

Degrees of freedom ``x = [z_s, theta_x, theta_y, z_t1..z_t4]`` (corners FL, FR, RL, RR).
Suspension ``i`` has extension ``d_i = J_i x`` with ``J_i = [1, y_i, x_i, -e_i]`` (Eq. 8's
corner kinematics), linear air-spring stiffness ``k_i = lambda p_m0 A^2 / (A h_m0 + V_aux)``
(which depends on the sprung mass), damping ``c_i`` and tyre stiffness ``k_t``:

    M x'' + C x' + K x = B q,   K = sum k_i J_i J_i^T + diag(0, 0, 0, k_t),
    C = sum c_i J_i J_i^T,      B[3 + i, i] = k_t.

A corner whose auxiliary volume sits behind an orifice adds one state, the reservoir's
relative gas density ``a_i`` (:mod:`busuq.envs.airspring`): its spring force is
``-k_c (d_i + e_i a_i)`` with the chamber stiffness ``k_c = lambda p_m0 A / h_m0`` and
``e = V_aux / A``, and ``a_i' = -beta_i [(1 + nu_i) a_i + d_i / h_m0]``. In the frequency
domain this is the complex dynamic stiffness ``K_i(w)`` of
:func:`busuq.envs.airspring.dynamic_stiffness`, which :func:`frf` uses; :func:`state_space`
gives the first-order system with the reservoir states for the modes. ``K`` of
:func:`system_matrices` holds the static (``w -> 0``) stiffness.

Everything is vectorised over masses: arrays carry a leading mass axis ``(n, ...)``.

Example:
    >>> from busuq.envs.params import BusParams
    >>> modes = modal_analysis(BusParams(), 12_200.0)
    >>> [m.name for m in modes][:3]
    ['roll', 'bounce', 'pitch']
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import linear_sum_assignment

from busuq.envs import mjcf
from busuq.envs.airspring import check_mass, reservoir_rate, static_state
from busuq.envs.params import BusParams

__all__ = ["Mode", "system_matrices", "state_space", "modal_analysis", "frf", "FRF_OUTPUTS"]

#: Outputs of :func:`frf` (complex amplitude per metre of road amplitude).
FRF_OUTPUTS = ("cg_accel_mps2", "corner_accel_mps2", "deflection_m", "wheel_load_n")

BODY_MODE_NAMES = ("bounce", "roll", "pitch")
WHEEL_MODE_NAMES = ("wheel_hop_bounce", "wheel_hop_pitch", "wheel_hop_roll", "wheel_hop_warp")
_WHEEL_PATTERNS = np.array([[1, 1, 1, 1], [1, 1, -1, -1], [1, -1, 1, -1], [1, -1, -1, 1]]) / 2.0


@dataclass(frozen=True)
class Mode:
    """One vibration mode (a complex-conjugate eigenvalue pair)."""

    name: str
    frequency_hz: float
    """Damped natural frequency Im(lambda) / 2 pi, Hz."""
    natural_frequency_hz: float
    """|lambda| / 2 pi, Hz: the natural frequency omega_n of the mode's equivalent
    one-degree-of-freedom oscillator (lambda = -zeta omega_n +- i omega_n sqrt(1 - zeta^2))."""
    undamped_frequency_hz: float
    """Eigenfrequency of the undamped system (C = 0, springs at their static stiffness),
    sqrt(eig(M^-1 K)) / 2 pi, Hz, of the undamped mode that matches this one (largest modal
    assurance criterion). Equals ``natural_frequency_hz`` only for proportional damping."""
    damping_ratio: float
    """-Re(lambda) / |lambda|."""
    shape: NDArray[np.complex128]
    """Displacement part of the eigenvector (7,), normalised to unit largest entry."""

    def to_dict(self) -> dict[str, float | str]:
        return {"name": self.name, "frequency_hz": self.frequency_hz,
                "natural_frequency_hz": self.natural_frequency_hz,
                "undamped_frequency_hz": self.undamped_frequency_hz,
                "damping_ratio": self.damping_ratio}


def _corner_arrays(params: BusParams) -> tuple[NDArray, NDArray, NDArray, NDArray, NDArray]:
    xs, ys = mjcf.corner_geometry(params)
    axles = [params.front] * 2 + [params.rear] * 2
    c = np.array([a.damper.damping_n_s_per_m for a in axles])
    kt = np.array([a.tyre.stiffness_n_per_m for a in axles])
    mt = np.array([a.unsprung_mass_kg for a in axles])
    return xs, ys, c, kt, mt


def _jacobian(params: BusParams) -> NDArray[np.float64]:
    """``(4, 7)``: row ``i`` is ``J_i`` (extension of suspension ``i`` per DOF)."""
    xs, ys = mjcf.corner_geometry(params)
    jac = np.zeros((4, 7))
    jac[:, 0], jac[:, 1], jac[:, 2] = 1.0, ys, xs
    jac[np.arange(4), 3 + np.arange(4)] = -1.0
    return jac


def system_matrices(params: BusParams, mass_kg: ArrayLike, *,
                    damping_n_s_per_m: ArrayLike | None = None
                    ) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """Linear ``M, C, K`` (``(n, 7, 7)``) and road input ``B`` (``(7, 4)``) for masses ``(n,)``.

    ``K`` holds the springs' static stiffness (for an orifice reservoir its ``w -> 0``
    limit; the frequency-dependent part is in :func:`frf` and :func:`state_space`).

    Args:
        params: bus parameters.
        mass_kg: scalar or ``(n,)`` sprung masses, kg.
        damping_n_s_per_m: damper coefficients (4,) (default: the parameters').
    """
    m = np.atleast_1d(check_mass(mass_kg))
    _, _, c, kt, mt = _corner_arrays(params)
    if damping_n_s_per_m is not None:
        c = np.broadcast_to(np.asarray(damping_n_s_per_m, float), (4,))
    k = static_state(params, m).stiffness_n_per_m  # (n, 4)
    jac = _jacobian(params)
    outer = jac[:, :, None] * jac[:, None, :]  # (4, 7, 7)
    K = np.einsum("ni,ijk->njk", k, outer)
    K[:, 3 + np.arange(4), 3 + np.arange(4)] += kt
    C = np.broadcast_to(np.einsum("i,ijk->jk", c, outer), K.shape).copy()
    n = m.size
    M = np.zeros((n, 7, 7))
    inertia = np.stack([mjcf.body_inertia(params, mi) for mi in m])
    M[:, 0, 0], M[:, 1, 1], M[:, 2, 2] = m, inertia[:, 0], inertia[:, 1]
    M[:, 3 + np.arange(4), 3 + np.arange(4)] = mt
    B = np.zeros((7, 4))
    B[3 + np.arange(4), np.arange(4)] = kt
    return M, C, K, B


def state_space(params: BusParams, mass_kg: float, *,
                damping_n_s_per_m: ArrayLike | None = None
                ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """First-order system ``z' = A z + B q`` about the equilibrium of ``mass_kg``.

    State ``z = [x (7), x' (7), a (r)]`` with one reservoir state ``a`` per corner whose
    auxiliary volume sits behind an orifice (``r = 0`` otherwise, and then ``A`` is the
    usual ``[[0, I], [-M^-1 K, -M^-1 C]]``).

    Returns:
        ``A`` ``(14 + r, 14 + r)`` and ``B`` ``(14 + r, 4)`` (road heights in).
    """
    M, C, K, Bq = (x[0] if x.ndim == 3 else x for x in
                   system_matrices(params, mass_kg, damping_n_s_per_m=damping_n_s_per_m))
    st = static_state(params, mass_kg)
    res = np.flatnonzero(st.has_reservoir)
    jac = _jacobian(params)
    kc = st.chamber_stiffness_n_per_m
    # the reservoir corners: replace the static spring by the chamber's, plus the state
    for i in res:
        K = K + (kc[i] - st.stiffness_n_per_m[i]) * np.outer(jac[i], jac[i])
    r = res.size
    minv = np.linalg.inv(M)
    A = np.zeros((14 + r, 14 + r))
    A[:7, 7:14] = np.eye(7)
    A[7:14, :7] = -minv @ K
    A[7:14, 7:14] = -minv @ C
    for j, i in enumerate(res):
        e = st.gas_offset_m[i]
        hm0 = st.height_m[i]
        beta = float(reservoir_rate(st.area_m2[i], st.pressure_pa[i], hm0,
                                    st.polytropic_index[i], st.auxiliary_volume_m3[i],
                                    st.conductance_m3_per_s_pa[i]))
        nu = st.auxiliary_volume_m3[i] / (st.area_m2[i] * hm0)
        A[7:14, 14 + j] = -minv @ (jac[i] * kc[i] * e)
        A[14 + j, :7] = -beta * jac[i] / hm0
        A[14 + j, 14 + j] = -beta * (1.0 + nu)
    B = np.zeros((14 + r, 4))
    B[7:14] = minv @ Bq
    return A, B


def _name_modes(M: NDArray, shapes: NDArray) -> list[str]:
    """Name 7 mode shapes (7, 7 complex, columns) by their dominant motion."""
    energy = np.abs(shapes) ** 2 * np.diag(M)[:, None]
    energy = energy / energy.sum(axis=0, keepdims=True)
    body_frac = energy[:3].sum(axis=0)
    body_modes = np.argsort(-body_frac)[:3]
    wheel_modes = np.setdiff1d(np.arange(7), body_modes)
    names = [""] * 7
    rows, cols = linear_sum_assignment(-energy[:3][:, body_modes])
    for r, cidx in zip(rows, cols, strict=True):
        names[body_modes[cidx]] = BODY_MODE_NAMES[r]
    wheel_part = shapes[3:, wheel_modes]
    wheel_part = wheel_part / np.linalg.norm(wheel_part, axis=0, keepdims=True)
    proj = np.abs(_WHEEL_PATTERNS @ wheel_part) ** 2
    rows, cols = linear_sum_assignment(-proj)
    for r, cidx in zip(rows, cols, strict=True):
        names[wheel_modes[cidx]] = WHEEL_MODE_NAMES[r]
    return names


def modal_analysis(params: BusParams, mass_kg: float, *,
                   damping_n_s_per_m: ArrayLike | None = None) -> list[Mode]:
    """The seven damped modes about the equilibrium of ``mass_kg``, sorted by frequency.

    Names: ``bounce``, ``roll``, ``pitch`` (the three modes with the most body kinetic
    energy, assigned by their dominant body DOF) and ``wheel_hop_bounce|pitch|roll|warp``
    (the wheel modes, assigned by the best-matching pattern of the four wheels: all in phase,
    front against rear, left against right, diagonal). Orifice reservoirs add real
    (relaxation) eigenvalues, which are not modes and are not listed.

    Raises:
        ValueError: a mass outside the allowed range, or an overdamped mode (no pair).
    """
    A, _ = state_space(params, mass_kg, damping_n_s_per_m=damping_n_s_per_m)
    M, _, K, _ = system_matrices(params, mass_kg, damping_n_s_per_m=damping_n_s_per_m)
    M, K = M[0], K[0]
    lam, vec = np.linalg.eig(A)
    pos = np.flatnonzero(lam.imag > 1e-9)
    if pos.size != 7:
        raise ValueError(
            f"expected 7 oscillatory modes at mass_kg={mass_kg!r} kg, found {pos.size} "
            "(a mode is overdamped)"
        )
    lam, shapes = lam[pos], vec[:7, pos]
    shapes = shapes / shapes[np.argmax(np.abs(shapes), axis=0), np.arange(7)]
    names = _name_modes(M, shapes)
    # undamped modes (C = 0): M^-1 K, matched to the damped ones by the modal assurance
    # criterion on the displacement shapes
    w2, phi = scipy.linalg.eigh(K, M)
    mac = np.abs(phi.T @ M @ shapes) ** 2 / (
        np.einsum("ij,jk,ki->i", phi.T, M, phi)[:, None]
        * np.real(np.einsum("ji,jk,ki->i", shapes.conj(), M, shapes))[None, :])
    rows, cols = linear_sum_assignment(-mac)
    undamped = np.empty(7)
    undamped[cols] = np.sqrt(np.maximum(w2[rows], 0.0)) / (2 * np.pi)
    modes = [
        Mode(name=names[j], frequency_hz=float(lam[j].imag / (2 * np.pi)),
             natural_frequency_hz=float(abs(lam[j]) / (2 * np.pi)),
             undamped_frequency_hz=float(undamped[j]),
             damping_ratio=float(-lam[j].real / abs(lam[j])), shape=shapes[:, j])
        for j in range(7)
    ]
    return sorted(modes, key=lambda md: md.frequency_hz)


def frf(params: BusParams, mass_kg: ArrayLike, frequency_hz: ArrayLike, *,
        rear_delay_s: float | None = None,
        damping_n_s_per_m: ArrayLike | None = None) -> dict[str, NDArray[np.complex128]]:
    """Frequency response from the road to the outputs, per metre of road amplitude.

    All four wheels see ``q = Q e^{i w t}`` (in phase) or the rear wheels ``Q e^{-i w tau}``
    (``rear_delay_s = tau``).

    Args:
        params: bus parameters.
        mass_kg: scalar or ``(n,)`` sprung masses.
        frequency_hz: ``(nf,)`` excitation frequencies, Hz (> 0).
        rear_delay_s: rear-axle delay tau = wheelbase / speed, s (None: in phase).

    Returns:
        ``{"cg_accel_mps2": (n, nf), "corner_accel_mps2": (n, nf, 4),
        "deflection_m": (n, nf, 4), "wheel_load_n": (n, nf, 4)}``, complex; wheel load is
        ``k_t (z_t - q)`` (positive = unloading).
    """
    f = np.atleast_1d(np.asarray(frequency_hz, float))
    if f.ndim != 1 or np.any(~np.isfinite(f)) or np.any(f <= 0):
        raise ValueError("frequency_hz must be a 1-D array of finite frequencies > 0 Hz")
    if rear_delay_s is not None and not (np.isfinite(rear_delay_s) and rear_delay_s >= 0):
        raise ValueError(f"rear_delay_s={rear_delay_s!r} s must be >= 0 s")
    M, C, K, B = system_matrices(params, mass_kg, damping_n_s_per_m=damping_n_s_per_m)
    w = 2 * np.pi * f
    Q = np.ones((f.size, 4), dtype=complex)
    if rear_delay_s:
        Q[:, 2:] = np.exp(-1j * w * rear_delay_s)[:, None]
    Z = (-(w**2)[None, :, None, None] * M[:, None] + 1j * w[None, :, None, None] * C[:, None]
         + K[:, None])  # (n, nf, 7, 7)
    st = static_state(params, np.atleast_1d(np.asarray(mass_kg, float)))
    if np.any(st.has_reservoir):  # frequency-dependent springs: K_i(w) instead of k_i
        jac = _jacobian(params)
        outer = jac[:, :, None] * jac[:, None, :]
        dk = np.moveaxis(st.dynamic_stiffness(f), 0, 1) - st.stiffness_n_per_m[:, None, :]
        Z = Z + np.einsum("nfi,ijk->nfjk", dk, outer)
    rhs = (Q @ B.T)[None, :, :, None]  # (1, nf, 7, 1)
    X = np.linalg.solve(Z, np.broadcast_to(rhs, Z.shape[:2] + (7, 1)))[..., 0]
    xs, ys = mjcf.corner_geometry(params)
    jac_body = np.stack([np.ones(4), ys, xs], axis=1)  # (4, 3)
    kt = np.array([params.front.tyre.stiffness_n_per_m] * 2
                  + [params.rear.tyre.stiffness_n_per_m] * 2)
    acc = -(w**2)[None, :, None] * X
    corner_disp = X[..., :3] @ jac_body.T
    return {
        "cg_accel_mps2": acc[..., 0],
        "corner_accel_mps2": acc[..., :3] @ jac_body.T,
        "deflection_m": corner_disp - X[..., 3:],
        "wheel_load_n": kt * (X[..., 3:] - Q[None]),
    }
