"""ISO 2631-1 frequency weighting W_k (vertical whole-body vibration, seated).

The weighting is defined by the standard (ISO 2631-1:1997, Annex A) as a product of four
analogue transfer functions in the Laplace variable ``s = j 2 pi f``:

- band limiting high-pass, f1 = 0.4 Hz, Q1 = 1/sqrt(2)::

      H_h(s) = s^2 / (s^2 + s w1 / Q1 + w1^2)

- band limiting low-pass, f2 = 100 Hz, Q2 = 1/sqrt(2)::

      H_l(s) = w2^2 / (s^2 + s w2 / Q2 + w2^2)

- acceleration-velocity transition, f3 = f4 = 12.5 Hz, Q4 = 0.63::

      H_t(s) = (1 + s / w3) / (1 + s / (Q4 w4) + s^2 / w4^2)

- upward step, f5 = 2.37 Hz, Q5 = 0.91, f6 = 3.35 Hz, Q6 = 0.91::

      H_s(s) = (1 + s / (Q5 w5) + s^2 / w5^2) / (1 + s / (Q6 w6) + s^2 / w6^2) (w5 / w6)^2

with ``w_i = 2 pi f_i``. ``W_k = H_h H_l H_t H_s``. The formula is the definition; the
standard's Table 3 values are |W_k| at the nominal one-third-octave frequencies, rounded
(the tests compare them).

Discrete filters use the bilinear transform with every corner frequency prewarped
(``w_i -> 2 fs tan(w_i / (2 fs))``) so that each section's response is exact at its own corner;
corners at or above 0.49 fs (e.g. f2 = 100 Hz at a 100 Hz control rate) are left unwarped,
since no discrete frequency corresponds to them. The upward step keeps its analogue gain
factor (w5/w6)^2, so the discrete response is exact at DC of that section. Each of the four
sections is one second-order section (scipy ``sos`` layout ``[b0, b1, b2, 1, a1, a2]``).

The env weights its acceleration at the physics step instead (:func:`wk_zoh`): the
analogue W_k discretised exactly for a piecewise-constant input, which is what an Euler
integrator's acceleration is (constant over each step). At a 2 ms step its response stays
within 0.4 dB of the analogue one up to 80 Hz, where a filter at a 100 Hz control rate
cannot weight anything above 50 Hz.

Pure numpy/scipy; from busuq only the shared validators are imported.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import linalg, signal

from busuq.utils.validation import check_count, check_number

__all__ = [
    "WK_CORNERS_HZ",
    "WkFilter",
    "wk_filter",
    "wk_response",
    "wk_sos",
    "wk_analogue_state_space",
    "wk_state_space",
    "wk_weighted_rms",
    "wk_zoh",
]

#: W_k parameters from ISO 2631-1 Table A.2 (frequencies in Hz, quality factors).
WK_CORNERS_HZ: dict[str, float] = {
    "f1_hz": 0.4,
    "f2_hz": 100.0,
    "f3_hz": 12.5,
    "f4_hz": 12.5,
    "q4": 0.63,
    "f5_hz": 2.37,
    "q5": 0.91,
    "f6_hz": 3.35,
    "q6": 0.91,
}
_Q_BAND = 1.0 / math.sqrt(2.0)

_FS_MIN_HZ = 10.0
_FS_MAX_HZ = 1.0e7
_PREWARP_MAX_FRACTION = 0.49


def _check_fs(fs_hz: float) -> float:
    return check_number("fs_hz", fs_hz, "Hz", _FS_MIN_HZ, _FS_MAX_HZ)


def _analogue_sections(warp: callable) -> list[tuple[np.ndarray, np.ndarray]]:
    """The four W_k sections as (b, a) polynomials in s (highest power first).

    Args:
        warp: maps a corner frequency in Hz to the angular frequency (rad/s) used in the
            design (identity ``2 pi f`` for the analogue response, prewarped for bilinear).
    """
    c = WK_CORNERS_HZ
    w1, w2 = warp(c["f1_hz"]), warp(c["f2_hz"])
    w3, w4 = warp(c["f3_hz"]), warp(c["f4_hz"])
    w5, w6 = warp(c["f5_hz"]), warp(c["f6_hz"])
    # Gain of the upward step from the unwarped corners (exact DC level of that section).
    step_gain = (c["f5_hz"] / c["f6_hz"]) ** 2
    return [
        (np.array([1.0, 0.0, 0.0]), np.array([1.0, w1 / _Q_BAND, w1**2])),
        (np.array([0.0, 0.0, w2**2]), np.array([1.0, w2 / _Q_BAND, w2**2])),
        (
            np.array([0.0, w4**2 / w3, w4**2]),
            np.array([1.0, w4 / c["q4"], w4**2]),
        ),
        (
            step_gain * (w6 / w5) ** 2 * np.array([1.0, w5 / c["q5"], w5**2]),
            np.array([1.0, w6 / c["q6"], w6**2]),
        ),
    ]


def wk_response(f_hz: np.ndarray | float) -> np.ndarray:
    """Complex analogue W_k response at frequencies ``f_hz``.

    Args:
        f_hz: frequencies in Hz, any shape, finite and >= 0.

    Returns:
        Complex array of the same shape: W_k(j 2 pi f) (dimensionless; |W_k| peaks at about
        1.054 near 6 Hz, is 0.482 at 1 Hz and 0.5 at DC of the step, tends to 0 at 0 and inf).

    Raises:
        ValueError: a frequency is negative or not finite.
    """
    f = np.asarray(f_hz, dtype=float)
    if not np.all(np.isfinite(f)) or np.any(f < 0):
        bad = float(f[~(np.isfinite(f) & (f >= 0))].ravel()[0])
        raise ValueError(f"f_hz={bad!r} Hz is outside the allowed range [0, inf) Hz")
    s = 2j * np.pi * f
    out = np.ones_like(s)
    for b, a in _analogue_sections(lambda fc: 2.0 * np.pi * fc):
        out = out * np.polyval(b, s) / np.polyval(a, s)
    return out


def wk_sos(fs_hz: float) -> np.ndarray:
    """Second-order sections of the discrete W_k filter at sample rate ``fs_hz``.

    Bilinear transform with every corner prewarped (corners >= 0.49 fs unwarped).

    Args:
        fs_hz: sample rate in Hz, in [10, 1e7].

    Returns:
        Array (4, 6), scipy ``sos`` layout ``[b0, b1, b2, 1, a1, a2]`` per row.

    Raises:
        ValueError: ``fs_hz`` outside [10, 1e7] Hz.
    """
    fs = _check_fs(fs_hz)

    def warp(fc: float) -> float:
        if fc < _PREWARP_MAX_FRACTION * fs:
            return 2.0 * fs * math.tan(math.pi * fc / fs)
        return 2.0 * math.pi * fc

    rows = []
    for b, a in _analogue_sections(warp):
        bz, az = signal.bilinear(b, a, fs=fs)
        bz = np.concatenate([np.zeros(3 - len(bz)), bz]) if len(bz) < 3 else bz
        az = np.concatenate([np.zeros(3 - len(az)), az]) if len(az) < 3 else az
        rows.append(np.concatenate([bz / az[0], az / az[0]]))
    return np.array(rows)


def wk_state_space(fs_hz: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """The W_k SOS cascade of :func:`wk_sos` as one state-space filter (8 states).

    Each direct-form-II-transposed section ``y = b0 x + z0, z0' = b1 x - a1 y + z1,
    z1' = b2 x - a2 y`` is ``z' = A_i z + B_i x, y = C_i z + D_i x`` with
    ``A_i = [[-a1, 1], [-a2, 0]]``, ``B_i = [b1 - a1 b0, b2 - a2 b0]``, ``C_i = [1, 0]``,
    ``D_i = b0``; the sections are chained (the output of one is the input of the next).
    The same filter as :class:`WkFilter`, in one matrix product per step (the env's
    episode core carries its state in its linear map).

    Args:
        fs_hz: sample rate in Hz, in [10, 1e7].

    Returns:
        ``(A^T (8, 8), B (8,), C (8,), D)`` for row-vector states ``z' = z A^T + x B``.
    """
    sos = wk_sos(fs_hz)
    ns = sos.shape[0]
    A = np.zeros((2 * ns, 2 * ns))
    B = np.zeros(2 * ns)
    # Running output map of the cascade so far: y_prev = Cp z + Dp x.
    Cp = np.zeros(2 * ns)
    Dp = 1.0
    for i in range(ns):
        b0, b1, b2, _, a1, a2 = sos[i]
        r = slice(2 * i, 2 * i + 2)
        Ai = np.array([[-a1, 1.0], [-a2, 0.0]])
        Bi = np.array([b1 - a1 * b0, b2 - a2 * b0])
        A[r, r] = Ai
        A[r, :] += np.outer(Bi, Cp)  # input of section i is the previous output
        B[r] = Bi * Dp
        # output of section i: y_i = z_i0 + b0 y_{i-1}
        Cn = b0 * Cp
        Cn[2 * i] += 1.0
        Dp = b0 * Dp
        Cp = Cn
    C, D = Cp, Dp
    return A.T.copy(), B, C, float(D)


def wk_analogue_state_space() -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """The analogue W_k as one continuous state-space system ``x' = A x + B a, y = C x + D a``.

    The four sections of the module docstring in series, each in controllable canonical
    form (``A_i = [[-a1, -a2], [1, 0]]``, ``B_i = [1, 0]``, ``C_i = [b1 - b0 a1,
    b2 - b0 a2]``, ``D_i = b0`` for ``(b0 s^2 + b1 s + b2) / (s^2 + a1 s + a2)``), the output
    of one the input of the next. ``D = 0`` (W_k falls off at high frequency).

    Returns:
        ``(A (8, 8), B (8,), C (8,), D)`` with ``C (j w I - A)^-1 B + D = W_k(j w)``.
    """
    A = np.zeros((0, 0))
    B = np.zeros(0)
    C = np.zeros(0)
    D = 1.0
    for b, a in _analogue_sections(lambda fc: 2.0 * np.pi * fc):
        b0, b1, b2 = b / a[0]
        _, a1, a2 = a / a[0]
        Ai = np.array([[-a1, -a2], [1.0, 0.0]])
        Bi = np.array([1.0, 0.0])
        Ci = np.array([b1 - b0 * a1, b2 - b0 * a2])
        n0 = A.shape[0]
        An = np.zeros((n0 + 2, n0 + 2))
        An[:n0, :n0] = A
        An[n0:, n0:] = Ai
        An[n0:, :n0] = np.outer(Bi, C)  # this section's input is the cascade's output so far
        A, B = An, np.concatenate([B, Bi * D])
        C, D = np.concatenate([b0 * C, Ci]), b0 * D
    return A, B, C, float(D)


def wk_zoh(timestep_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The analogue W_k discretised exactly for an input held constant over each step.

    ``x_{n+1} = Phi x_n + Gamma a_n``, ``y_{n+1} = C x_{n+1}`` is the analogue filter of
    :func:`wk_analogue_state_space` driven by ``a(t) = a_n`` on ``[t_n, t_n + h)``: with
    MuJoCo's Euler integrator the acceleration is exactly that (``v_{n+1} = v_n + h a_n``),
    so the output samples are the W_k-weighted acceleration of the simulated motion without
    approximation. ``Phi = exp(A h)``, ``Gamma = int_0^h exp(A s) ds B`` (one matrix
    exponential of the augmented system).

    As a digital filter its response ``C (z I - Phi)^-1 Gamma`` at ``z = exp(j w h)``
    differs from the analogue W_k by the hold's ``sinc(f h)`` (-0.39 dB at 80 Hz for
    h = 2 ms; tested against ISO 2631-1's tabulated weights).

    Args:
        timestep_s: the step h in s, in (0, 0.01].

    Returns:
        ``(Phi (8, 8), Gamma (8,), C (8,))``.

    Example:
        >>> phi, gamma, c = wk_zoh(0.002)
        >>> phi.shape, gamma.shape, c.shape
        ((8, 8), (8,), (8,))
    """
    h = check_number("timestep_s", timestep_s, "s", 0.0, 0.01, lo_open=True)
    A, B, C, D = wk_analogue_state_space()
    if D != 0.0:  # pragma: no cover - a property of the weighting
        raise ValueError("the W_k state space has a direct term; the hold needs D = 0")
    n = A.shape[0]
    aug = np.zeros((n + 1, n + 1))
    aug[:n, :n] = A * h
    aug[:n, n] = B * h
    e = linalg.expm(aug)
    return e[:n, :n].copy(), e[:n, n].copy(), C.copy()


def wk_filter(accel: np.ndarray, fs_hz: float) -> np.ndarray:
    """W_k-weight acceleration signals sampled at ``fs_hz`` (filter starts at rest).

    Args:
        accel: accelerations in m/s^2, shape (..., T), uniformly sampled along the last axis.
        fs_hz: sample rate in Hz, in [10, 1e7].

    Returns:
        Weighted accelerations in m/s^2, shape (..., T).

    Raises:
        ValueError: bad ``fs_hz`` or non-finite ``accel``.
    """
    x = np.asarray(accel, dtype=float)
    if x.ndim == 0:
        raise ValueError("accel must have at least one dimension (time on the last axis)")
    if not np.all(np.isfinite(x)):
        raise ValueError("accel contains non-finite values; allowed: finite m/s^2")
    return signal.sosfilt(wk_sos(fs_hz), x, axis=-1)


def wk_weighted_rms(accel: np.ndarray, fs_hz: float, *, discard_s: float = 0.0) -> np.ndarray:
    """ISO 2631-1 W_k frequency-weighted RMS acceleration a_w.

    Args:
        accel: accelerations in m/s^2, shape (..., T), sampled at ``fs_hz`` on the last axis.
        fs_hz: sample rate in Hz, in [10, 1e7].
        discard_s: leading time in s excluded from the mean (filter transient), in
            [0, T / fs_hz).

    Returns:
        a_w in m/s^2, shape (...) (a float for 1-D input).

    Raises:
        ValueError: bad ``fs_hz``, ``discard_s`` or ``accel``.
    """
    y = wk_filter(accel, fs_hz)
    n = y.shape[-1]
    fs = float(fs_hz)
    if not (math.isfinite(discard_s) and 0.0 <= discard_s < n / fs):
        raise ValueError(
            f"discard_s={discard_s!r} s is outside the allowed range [0, {n / fs:g}) s "
            f"(signal length)"
        )
    k = int(round(discard_s * fs))
    rms = np.sqrt(np.mean(y[..., k:] ** 2, axis=-1))
    return float(rms) if rms.ndim == 0 else rms


class WkFilter:
    """Streaming W_k filter, one sample per call, batched over any array shape.

    Direct-form II transposed second-order sections, state shape (4, 2, *shape). Also keeps
    the running weighted mean square since the last :meth:`reset`.

    Args:
        fs_hz: sample rate in Hz (the control rate, e.g. 100 Hz for a 10 ms step), [10, 1e7].
        shape: batch shape of one sample, e.g. ``(n_envs,)``; ``()`` for a scalar signal.

    Example:
        >>> f = WkFilter(100.0, shape=(2,))
        >>> y = f.step(np.array([0.1, -0.2]))
        >>> y.shape
        (2,)
    """

    def __init__(self, fs_hz: float, shape: tuple[int, ...] = ()) -> None:
        self.fs_hz = _check_fs(fs_hz)
        self.shape = tuple(check_count(f"shape[{i}]", s) for i, s in enumerate(shape))
        sos = wk_sos(self.fs_hz)
        self._b = sos[:, :3].copy()
        self._a = sos[:, 3:].copy()
        self._z = np.zeros((len(sos), 2, *self.shape))
        self._sum_sq = np.zeros(self.shape)
        self._count = np.zeros(self.shape, dtype=np.int64)

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Return to rest (zero state, zero running mean square).

        Args:
            mask: optional boolean array of ``shape``; only those entries are reset (for
                vectorised envs that reset some members).
        """
        if mask is None:
            self._z[...] = 0.0
            self._sum_sq[...] = 0.0
            self._count[...] = 0
            return
        m = np.asarray(mask, dtype=bool)
        if m.shape != self.shape:
            raise ValueError(f"mask shape {m.shape} does not match filter shape {self.shape}")
        self._z[:, :, m] = 0.0
        self._sum_sq[m] = 0.0
        self._count[m] = 0

    def step(self, x: np.ndarray | float) -> np.ndarray:
        """Filter one sample.

        Args:
            x: acceleration in m/s^2, shape ``shape``.

        Returns:
            Weighted acceleration in m/s^2, shape ``shape``.
        """
        y = np.asarray(x, dtype=float)
        if y.shape != self.shape:
            y = np.broadcast_to(y, self.shape)
        z = self._z
        for i in range(self._b.shape[0]):
            b0, b1, b2 = self._b[i]
            _, a1, a2 = self._a[i]
            out = b0 * y + z[i, 0]
            z[i, 0] = b1 * y - a1 * out + z[i, 1]
            z[i, 1] = b2 * y - a2 * out
            y = out
        self._sum_sq += y * y
        self._count += 1
        return y

    def rms(self) -> np.ndarray:
        """Running weighted RMS in m/s^2 of each member since its last reset, shape ``shape``.

        Members with no sample yet report 0.
        """
        return np.sqrt(self._sum_sq / np.maximum(self._count, 1))
