"""Random-road responses of the linearised bus: exact spectral RMS over a frequency band.

The road is an ISO 8608 profile with the one-sided spatial displacement PSD
``G_d(n) = G_d(n0) (n / n0)^-2`` (``n0`` = 0.1 cycles/m). At a constant speed ``v`` the
profile under a wheel is a random process in time with the one-sided temporal PSD

    S_q(f) = G_d(f / v) / v = G_d(n0) n0^2 v / f^2      (m^2/Hz, f = n v)

The left and right tracks are independent with the same PSD. Each rear wheel runs on its
front wheel's track delayed by ``tau = (l_f + l_r) / v``, so an output ``y`` of the linear
system ``M x'' + C x' + K x = B q`` with the complex responses ``H_i(f)`` to a unit road
height under wheel ``i`` (FL, FR, RL, RR) responds to the left track through

    G_L(f) = H_FL(f) + H_RL(f) e^{-i 2 pi f tau}

and to the right track through ``G_R(f) = H_FR + H_RR e^{-i 2 pi f tau}``. The tracks being
independent, the PSD of ``y`` is ``(|G_L|^2 + |G_R|^2) S_q`` and

    |G_L|^2 = |H_FL|^2 + |H_RL|^2 + 2 Re(H_FL conj(H_RL) e^{+i 2 pi f tau})

carries the front/rear cross-spectral term of the delayed pair (it is what makes pitch and
heave respond differently at different speeds). The mean square over the band
``[f1, f2]`` is ``integral (|G_L|^2 + |G_R|^2) S_q df``, times ``|W_k(f)|^2`` for the ISO
2631-1 weighted acceleration.

The integral is evaluated by composite Gauss-Legendre quadrature: panels of constant width
in ``log f`` up to :data:`LOG_PANEL_END_HZ` (resolving lightly damped body modes near 1 Hz)
and of constant width in ``f`` above it (resolving the ``e^{i 2 pi f tau}`` oscillation of the
delay term), :data:`NODES_PER_PANEL` nodes each. With the defaults the result agrees with an
adaptive ``scipy.integrate.quad_vec`` of the same integrand within 1e-5 relative at the
ends of the mass range for the test designs (2.5-6e-6 measured; the tests allow 2e-5).
The responses at all (mass, frequency) pairs are one batched
``numpy.linalg.solve`` of ``(K - w^2 M + i w C) X = B Q`` for the two track inputs.

Everything here is a pure function of its arguments.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray

from busuq.envs import mjcf
from busuq.envs.airspring import dynamic_stiffness, static_state
from busuq.envs.iso2631 import wk_response
from busuq.envs.linear import system_matrices
from busuq.envs.params import BusParams
from busuq.envs.roads import ISO8608_GD_N0_M3, ISO8608_N0_CPM
from busuq.utils.validation import check_choice, check_number

__all__ = [
    "LOG_PANEL_END_HZ",
    "NODES_PER_PANEL",
    "RoadSpectrum",
    "Responses",
    "frequency_nodes",
    "responses",
    "road_psd",
]

#: Gauss-Legendre nodes per unit of the node coordinate s (one panel).
NODES_PER_PANEL: int = 6
#: The base node density is uniform in log f below this frequency and uniform in f above, Hz.
LOG_PANEL_END_HZ: float = 8.0
#: Base density: one panel per this increment of ln f (below LOG_PANEL_END_HZ).
LOG_PANEL_WIDTH: float = 0.15
#: Extra panels given to each lightly damped mode (a Lorentzian node density at its pole).
PANELS_PER_MODE: float = 2.0

def road_psd(frequency_hz: ArrayLike, speed_mps: float, gd_n0_m3: float,
             n0_cpm: float = ISO8608_N0_CPM) -> NDArray[np.float64]:
    """One-sided temporal road PSD ``S_q(f) = G_d(n0) n0^2 v / f^2``, m^2/Hz.

    Args:
        frequency_hz: temporal frequencies f > 0, Hz.
        speed_mps: vehicle speed v, m/s.
        gd_n0_m3: ``G_d(n0)``, m^3 (ISO 8608 class C: 256e-6).
        n0_cpm: reference spatial frequency, cycles/m.
    """
    f = np.asarray(frequency_hz, dtype=float)
    return gd_n0_m3 * n0_cpm**2 * speed_mps / f**2


def _base_coordinate(f: NDArray, f1: float, f2: float, dlog: float) -> tuple[NDArray, NDArray]:
    """Base node coordinate s_b(f) (uniform in ln f up to LOG_PANEL_END_HZ, then in f).

    Returns ``(s_b, ds_b/df)``.
    """
    fm = min(max(LOG_PANEL_END_HZ, f1), f2)
    low = f <= fm
    s = np.where(low, np.log(np.minimum(f, fm) / f1) / dlog,
                 math.log(fm / f1) / dlog + (f - fm) / (dlog * fm))
    rho = np.where(low, 1.0 / (dlog * f), 1.0 / (dlog * fm))
    return s, rho


def _pole_terms(M: NDArray, C: NDArray, K: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """Frequencies, half-widths (Hz) and extra-panel weights of the modes, ``(n, 2 ndof)``.

    Every eigenvalue ``lambda`` of the first-order system contributes a Lorentzian node
    density centred at ``|Im lambda| / 2 pi`` with half-width ``|Re lambda| / 2 pi`` and
    ``PANELS_PER_MODE (1 - zeta)^2`` panels per conjugate pair (``zeta = -Re lambda /
    |lambda|``); an overdamped (real) eigenvalue gets none, and the weight goes to zero
    smoothly as a mode approaches critical damping, so the nodes are smooth functions of
    the parameters.
    """
    n, d = M.shape[0], M.shape[1]
    minv = 1.0 / np.diagonal(M, axis1=1, axis2=2)
    A = np.zeros((n, 2 * d, 2 * d))
    A[:, :d, d:] = np.eye(d)
    A[:, d:, :d] = -minv[:, :, None] * K
    A[:, d:, d:] = -minv[:, :, None] * C
    lam = np.sort_complex(np.linalg.eigvals(A))
    # a conjugate pair is adjacent after sorting (equal real parts), so every second
    # eigenvalue holds one member of each pair; real eigenvalues get no weight anyway
    lam = lam[:, 1::2]
    mag = np.abs(lam)
    zeta = np.clip(-lam.real / np.maximum(mag, 1e-300), 0.0, 1.0)
    fk = np.abs(lam.imag) / (2.0 * np.pi)
    gk = np.maximum(np.abs(lam.real), 1e-9) / (2.0 * np.pi)
    wk = PANELS_PER_MODE * (1.0 - zeta) ** 2
    return fk, gk, wk


def _coordinate(f: NDArray, f1: float, f2: float, dlog: float, fk: NDArray, gk: NDArray,
                wk: NDArray) -> tuple[NDArray, NDArray]:
    """Node coordinate s(f) and density ds/df, ``f`` of shape (n, m), poles (n, k)."""
    sb, rb = _base_coordinate(f, f1, f2, dlog)
    x = (f[:, :, None] - fk[:, None, :]) / gk[:, None, :]
    x1 = (f1 - fk) / gk
    s = sb + np.sum(wk[:, None, :] / np.pi * (np.arctan(x) - np.arctan(x1)[:, None, :]),
                    axis=-1)
    rho = rb + np.sum(wk[:, None, :] / (np.pi * gk[:, None, :]) / (1.0 + x * x), axis=-1)
    return s, rho


def frequency_nodes(M: NDArray, C: NDArray, K: NDArray, band_hz: tuple[float, float], *,
                    refine: int = 1) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Quadrature nodes and weights over ``band_hz`` adapted to each mass's modes.

    A composite Gauss-Legendre rule in a node coordinate ``s(f)`` whose density
    ``ds/df`` is a base density (uniform in ``ln f`` to :data:`LOG_PANEL_END_HZ`, then in
    ``f``) plus a Lorentzian at every lightly damped pole (:func:`_pole_terms`). In ``s`` a
    resonance peak of the integrand is flat, so a fixed number of nodes resolves any
    damping; the nodes move smoothly with the parameters (no jumps for finite-difference
    gradients). The number of panels is fixed by the band and the number of modes, not by
    the parameters.

    Args:
        M, C, K: ``(n, d, d)`` mass (diagonal), damping and stiffness matrices.
        band_hz: ``(f1, f2)``, Hz.
        refine: panels per unit of ``s`` (1: the default rule; 2, 4...: finer rules for
            convergence checks).

    Returns:
        ``(f_hz, weight_hz)``, both ``(n, nf)``: ``sum_j weight[i, j] g(f[i, j])``
        approximates ``integral_{f1}^{f2} g(f) df`` for mass ``i``.
    """
    f1, f2 = float(band_hz[0]), float(band_hz[1])
    if not (0.0 < f1 < f2 and math.isfinite(f2)):
        raise ValueError(f"band_hz={band_hz!r} Hz must satisfy 0 < f1 < f2 < inf")
    dlog = LOG_PANEL_WIDTH
    n = M.shape[0]
    fk, gk, wk = _pole_terms(M, C, K)
    s_end, _ = _coordinate(np.full((n, 1), f2), f1, f2, dlog, fk, gk, wk)
    s_end = s_end[:, 0]
    # a fixed panel count: the largest s(f2) any parameters can give
    sb_end = float(_base_coordinate(np.array(f2), f1, f2, dlog)[0])
    npanel = int(math.ceil(refine * (sb_end + PANELS_PER_MODE * M.shape[1])))
    if refine < 1:
        raise ValueError(f"refine={refine!r} must be an integer >= 1")
    x, w = np.polynomial.legendre.leggauss(NODES_PER_PANEL)
    t = ((np.arange(npanel)[:, None] + 0.5 * (x[None, :] + 1.0)) / npanel).ravel()
    wt = np.tile(0.5 * w / npanel, npanel)
    target = s_end[:, None] * t[None, :]  # (n, nf)
    # invert s(f) = target: bracket on a table, then safeguarded Newton
    ftab = np.geomspace(f1, f2, 2 * target.shape[1])
    stab, _ = _coordinate(np.broadcast_to(ftab, (n, ftab.size)), f1, f2, dlog, fk, gk, wk)
    idx = np.stack([np.searchsorted(stab[i], target[i]) for i in range(n)])
    idx = np.clip(idx, 1, ftab.size - 1)
    lo, hi = ftab[idx - 1], ftab[idx]
    slo = np.take_along_axis(stab, idx - 1, axis=1)
    shi = np.take_along_axis(stab, idx, axis=1)
    f = lo + (hi - lo) * np.clip((target - slo) / np.maximum(shi - slo, 1e-300), 0.0, 1.0)
    tol = 1e-12 * np.max(s_end)
    for _ in range(100):
        s, rho = _coordinate(f, f1, f2, dlog, fk, gk, wk)
        r = s - target
        if np.all(np.abs(r) <= tol):
            break
        lo = np.where(r < 0, f, lo)
        hi = np.where(r > 0, f, hi)
        step = f - r / rho
        f = np.where((step >= lo) & (step <= hi), step, 0.5 * (lo + hi))
    else:  # pragma: no cover - s is smooth and monotone; Newton-bisection always converges
        raise RuntimeError("frequency_nodes: the node coordinate did not invert")
    weight = s_end[:, None] * wt[None, :] / rho
    return f, weight


@dataclass(frozen=True)
class RoadSpectrum:
    """The random road and the frequency band of the RMS integrals.

    Attributes:
        iso_class: ISO 8608 class letter (sets ``gd_n0_m3`` unless that is given).
        gd_n0_m3: ``G_d(n0)``, m^3 (default: the class's, 256e-6 for C).
        speed_mps: vehicle speed, m/s (13.89 = 50 km/h).
        band_hz: temporal frequency band of the RMS integrals, Hz.
        tracks: ``"independent"`` left/right tracks (default) or ``"identical"`` (both the
            same profile; used to check the cross-spectral terms against ``linear.frf``).
    """

    iso_class: str = "C"
    gd_n0_m3: float | None = None
    speed_mps: float = 13.89
    band_hz: tuple[float, float] = (0.1, 40.0)
    tracks: str = "independent"

    def __post_init__(self) -> None:
        check_choice("iso_class", self.iso_class, tuple(ISO8608_GD_N0_M3))
        if self.gd_n0_m3 is not None:
            check_number("gd_n0_m3", self.gd_n0_m3, "m^3", 0.0, 1.0, lo_open=True)
        check_number("speed_mps", self.speed_mps, "m/s", 0.0, 100.0, lo_open=True)
        lo, hi = self.band_hz
        check_number("band_hz[0]", lo, "Hz", 0.0, 1000.0, lo_open=True)
        check_number("band_hz[1]", hi, "Hz", lo, 1000.0, lo_open=True)
        check_choice("tracks", self.tracks, ("independent", "identical"))

    @property
    def gd(self) -> float:
        """``G_d(n0)`` in m^3."""
        return float(self.gd_n0_m3 if self.gd_n0_m3 is not None
                     else ISO8608_GD_N0_M3[self.iso_class])

    def psd(self, frequency_hz: ArrayLike) -> NDArray[np.float64]:
        """One-sided temporal PSD of one track, m^2/Hz."""
        return road_psd(frequency_hz, self.speed_mps, self.gd)

    def to_dict(self) -> dict:
        return {"iso_class": self.iso_class, "gd_n0_m3": self.gd, "n0_cpm": ISO8608_N0_CPM,
                "speed_mps": self.speed_mps, "band_hz": list(self.band_hz),
                "tracks": self.tracks}


@dataclass(frozen=True)
class Responses:
    """RMS responses of one design at each mass, and its static state.

    Every array has a leading mass axis ``(n,)``; per-corner arrays are ``(n, 4)``
    (FL, FR, RL, RR).
    """

    mass_kg: NDArray[np.float64]
    wk_rms_mps2: NDArray[np.float64]
    """ISO 2631-1 W_k-weighted RMS of the CG vertical acceleration, m/s^2."""
    accel_rms_mps2: NDArray[np.float64]
    """Unweighted RMS of the CG vertical acceleration, m/s^2."""
    deflection_rms_m: NDArray[np.float64]
    """RMS suspension deflection per corner, m."""
    wheel_load_rms_n: NDArray[np.float64]
    """RMS dynamic wheel load ``k_t (z_t - q)`` per wheel, N."""
    static_wheel_load_n: NDArray[np.float64]
    """Static wheel load: spring load plus ``m_t g``, N."""
    static_height_m: NDArray[np.float64]
    gauge_pressure_pa: NDArray[np.float64]
    """Static gauge pressure ``p_m0 - p_atm``, Pa."""

    @cached_property
    def dlc(self) -> NDArray[np.float64]:
        """Dynamic load coefficient RMS(F_d) / static wheel load per wheel, (n, 4)."""
        return self.wheel_load_rms_n / self.static_wheel_load_n

    def travel_ratio(self, clearance_m: float) -> NDArray[np.float64]:
        """``3 RMS deflection / (static height - clearance_m)`` per corner, (n, 4).

        Infinite where the static height is at or below the clearance (no travel left).
        """
        room = self.static_height_m - clearance_m
        with np.errstate(divide="ignore"):
            return np.where(room > 0, 3.0 * self.deflection_rms_m / np.maximum(room, 1e-300),
                            np.inf)


def responses(params: BusParams, mass_kg: ArrayLike, road: RoadSpectrum | None = None, *,
              refine: int = 1) -> Responses:
    """Exact band-limited RMS responses of the linearised bus on the random road.

    Args:
        params: bus parameters (one design).
        mass_kg: ``(n,)`` sprung masses, kg (each linearised about its own equilibrium).
        road: the road spectrum and band (default: ISO 8608 class C, 13.89 m/s, 0.1-40 Hz).
        refine: frequency panels split this many times (convergence checks).

    Returns:
        :class:`Responses`.

    An orifice-connected reservoir enters through its complex dynamic stiffness ``K_i(w)``
    per corner (:func:`busuq.envs.airspring.dynamic_stiffness`), added to the impedance in
    place of its static stiffness, exactly as :func:`busuq.envs.linear.frf` does.

    Raises:
        ValueError: a mass the static state refuses.
    """
    road = road or RoadSpectrum()
    m = np.atleast_1d(np.asarray(mass_kg, dtype=float))
    state = static_state(params, m)
    M, C, K, B = system_matrices(params, m)
    f, wf = frequency_nodes(M, C, K, road.band_hz, refine=refine)
    w = 2.0 * np.pi * f  # (n, nf)
    w_psd = wf * road.psd(f)
    wk2 = np.abs(wk_response(f)) ** 2
    n, nf = f.shape
    # Z(w) = K - w^2 M + i w C, (n, nf, 7, 7); M is diagonal
    Z = np.empty((n, nf, 7, 7), dtype=complex)
    Z.real[...] = K[:, None]
    Z.imag[...] = w[:, :, None, None] * C[:, None]
    diag = np.arange(7)
    Z.real[:, :, diag, diag] -= (w**2)[:, :, None] * np.diagonal(M, axis1=1, axis2=2)[:, None]
    if np.any(state.has_reservoir):  # frequency-dependent springs: K_i(w) - k_i per corner
        g = np.where(state.has_reservoir, state.conductance_m3_per_s_pa, np.inf)[:, None]
        kd = dynamic_stiffness(f[:, :, None], state.area_m2[:, None], state.pressure_pa[:, None],
                               state.height_m[:, None], state.polytropic_index[:, None],
                               state.auxiliary_volume_m3[:, None], g)  # (n, nf, 4)
        jac = np.zeros((4, 7))
        xs0, ys0 = mjcf.corner_geometry(params)
        jac[:, 0], jac[:, 1], jac[:, 2] = 1.0, ys0, xs0
        jac[np.arange(4), 3 + np.arange(4)] = -1.0
        Z += np.einsum("nfi,ijk->nfjk", kd - state.stiffness_n_per_m[:, None, :],
                       jac[:, :, None] * jac[:, None, :])
    tau = params.wheelbase_m / road.speed_mps
    delay = np.exp(-1j * w * tau)  # (n, nf)
    # road heights under FL, FR, RL, RR for a unit left / right track: (n, nf, 4, tracks)
    if road.tracks == "independent":
        Q = np.zeros((n, nf, 4, 2), dtype=complex)
        Q[..., 0, 0] = 1.0
        Q[..., 2, 0] = delay
        Q[..., 1, 1] = 1.0
        Q[..., 3, 1] = delay
    else:
        Q = np.zeros((n, nf, 4, 1), dtype=complex)
        Q[..., 0:2, 0] = 1.0
        Q[..., 2:4, 0] = delay[..., None]
    rhs = B @ Q  # (n, nf, 7, tracks)
    X = np.linalg.solve(Z, rhs)
    xs, ys = mjcf.corner_geometry(params)
    jac_body = np.stack([np.ones(4), ys, xs], axis=1)  # (4, 3)
    kt = np.array([params.front.tyre.stiffness_n_per_m] * 2
                  + [params.rear.tyre.stiffness_n_per_m] * 2)
    mt = np.array([params.front.unsprung_mass_kg] * 2 + [params.rear.unsprung_mass_kg] * 2)

    def mean_square(y: NDArray, weight: NDArray) -> NDArray:
        # y (n, nf, [4,] tracks): sum over tracks of |y|^2, integrated over f
        p = (y.real**2 + y.imag**2).sum(axis=-1)
        return (
            p * weight.reshape(weight.shape + (1,) * (p.ndim - 2))).sum(axis=1)

    acc = -(w**2)[:, :, None] * X[:, :, 0, :]
    defl = jac_body @ X[:, :, :3, :] - X[:, :, 3:, :]
    wl = kt[None, None, :, None] * (X[:, :, 3:, :] - Q)
    acc_ms = mean_square(acc, w_psd)
    wk_ms = mean_square(acc, w_psd * wk2)
    defl_ms = mean_square(defl, w_psd)
    wl_ms = mean_square(wl, w_psd)
    return Responses(
        mass_kg=m,
        wk_rms_mps2=np.sqrt(wk_ms),
        accel_rms_mps2=np.sqrt(acc_ms),
        deflection_rms_m=np.sqrt(defl_ms),
        wheel_load_rms_n=np.sqrt(wl_ms),
        static_wheel_load_n=state.load_n + mt * params.gravity_mps2,
        static_height_m=np.asarray(state.height_m, dtype=float),
        gauge_pressure_pa=np.asarray(state.gauge_pressure_pa, dtype=float),
    )
