"""Road excitations for the bus model: sine, the paper's Eq. 9 noise, ISO 8608, bump, CSV.

A road is an object with

- ``heights(t_s) -> ndarray`` of shape ``t_s.shape + (4,)`` (so ``(len(t_s), 4)`` for a 1-D
  grid), road heights in metres under the corners ordered FL, FR, RL, RR;
- ``duration_s``: the end of the data in seconds, or ``None`` if the road is unbounded;
- ``describe() -> dict``: JSON-able parameters; ``make_road(**road.describe())`` rebuilds
  the same road (the random seed is recorded, also when it was drawn fresh).

Conventions (see ``docs/roads.md``):

- The front wheels are at the abscissa ``u`` (time ``t`` for time-domain roads, distance
  ``x = v t`` for spatial roads); the rear wheels lag by the rear delay ``tau = wheelbase / v``
  (or the wheelbase in distance). Left and right tracks may differ.
- Before its start (``u < 0``, which includes the rear wheels for ``t < tau``) a road holds its
  starting height. Every generated road starts at height 0, so the bus starts in its flat-road
  equilibrium: sine ``A sin(2 pi f t)`` is 0 at ``t = 0``; the Eq. 9 noise starts from
  ``q(0) = 0`` (``start="rest"``); the ISO 8608 profile is faded in with a raised-cosine ramp
  over the first ``ramp_length_m``; the bump is a (1 - cos) shape starting at 0. A CSV road
  holds its first row (the file decides).
- Evaluation is deterministic for a given object: random roads draw all their numbers from
  a seed fixed at construction (SPEC 7: ``rng`` Generator or ``seed``); the Eq. 9 road is
  generated lazily in chunks whose noise depends only on (seed, track, chunk index), so the
  values never depend on the order or the grid of the queries.

Pure numpy/scipy; from busuq only the shared validators, the UTF-8 text reader and the
corner names are imported.
"""

from __future__ import annotations

import csv
import functools
import inspect
import io
import math
import os
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np
from scipy import fft as sp_fft
from scipy import signal

from busuq.envs.names import CORNERS as _MODEL_CORNERS
from busuq.utils.textio import read_text
from busuq.utils.validation import check_choice, check_count, check_number

__all__ = [
    "CORNERS",
    "ISO8608_BAND_CPM",
    "ISO8608_GD_N0_M3",
    "ISO8608_N0_CPM",
    "PAPER_SPEED_MPS",
    "PAPER_WHEELBASE_M",
    "ROAD_KINDS",
    "BumpRoad",
    "CsvRoad",
    "Iso8608Road",
    "PaperNoiseRoad",
    "Road",
    "SineRoad",
    "bump_road",
    "csv_road",
    "iso8608_rms_m",
    "iso8608_road",
    "iso8608_roads",
    "make_road",
    "paper_noise_coefficient",
    "paper_noise_road",
    "paper_noise_stationary_rms_m",
    "rear_delay_s",
    "rear_track_coherence",
    "sine_road",
]

#: Corner order of ``heights`` columns (the paper's wheels 1-4): the model's corners
#: (:data:`busuq.envs.names.CORNERS`) as labels.
CORNERS: tuple[str, ...] = tuple(c.upper() for c in _MODEL_CORNERS)

#: Paper, section 2.2: vehicle speed v in Eq. 9, m/s.
PAPER_SPEED_MPS: float = 16.67
#: Paper, Table 1: wheelbase l_f + l_r = 4.425 m + 4.425 m.
PAPER_WHEELBASE_M: float = 8.85

#: ISO 8608 reference spatial frequency n0, cycles/m.
ISO8608_N0_CPM: float = 0.1
#: ISO 8608 spatial frequency band of the classification, cycles/m.
ISO8608_BAND_CPM: tuple[float, float] = (0.011, 2.83)
#: ISO 8608 displacement PSD G_d(n0) by class (geometric mean of the class), m^3.
ISO8608_GD_N0_M3: dict[str, float] = {
    "A": 16e-6,
    "B": 64e-6,
    "C": 256e-6,
    "D": 1024e-6,
    "E": 4096e-6,
    "F": 16384e-6,
    "G": 65536e-6,
    "H": 262144e-6,
}

_MAX_GRID_POINTS = 2**25


# --------------------------------------------------------------------------- validation
def _rear_delay(rear_delay_s: float | None) -> float | None:
    """``rear_delay_s`` in [0, 60] s, or None (no delay given)."""
    if rear_delay_s is None:
        return None
    return check_number("rear_delay_s", rear_delay_s, "s", 0.0, 60.0)


def _entropy(seed: int | None, rng: np.random.Generator | None) -> int:
    """One integer seed from ``seed`` or ``rng`` (fresh OS entropy if both are None)."""
    if seed is not None and rng is not None:
        raise ValueError("give either seed or rng, not both")
    if rng is not None:
        if not isinstance(rng, np.random.Generator):
            raise ValueError(f"rng={rng!r} is not a numpy.random.Generator")
        return int(rng.integers(0, 2**63))
    if seed is None:
        return int(np.random.SeedSequence().entropy % 2**63)
    return check_count("seed", seed, 0)


def _times(t_s: np.ndarray | float) -> np.ndarray:
    t = np.asarray(t_s, dtype=float)
    if not np.all(np.isfinite(t)):
        raise ValueError("t_s contains non-finite times; allowed: finite seconds")
    return t


def rear_delay_s(wheelbase_m: float, speed_mps: float) -> float:
    """Delay tau = wheelbase / speed between the front and the rear wheels, in s.

    Args:
        wheelbase_m: l_f + l_r in m, in (0, 100].
        speed_mps: vehicle speed in m/s, in (0, 100].
    """
    wb = check_number("wheelbase_m", wheelbase_m, "m", 0.0, 100.0, lo_open=True)
    v = check_number("speed_mps", speed_mps, "m/s", 0.0, 100.0, lo_open=True)
    return wb / v


# --------------------------------------------------------------------------- base class
class Road(ABC):
    """A road under the four wheels; see the module docstring for the contract.

    Subclasses define ``_track_values(u)`` (left and right heights at abscissae ``u >= 0``),
    ``_abscissa(t)`` (front-wheel abscissa for time ``t``) and ``_lag`` (rear lag in the same
    abscissa unit).
    """

    duration_s: float | None = None
    _lag: float = 0.0

    @abstractmethod
    def _track_values(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Left and right heights (m) at abscissae ``u >= 0`` (1-D)."""

    def _abscissa(self, t: np.ndarray) -> np.ndarray:
        return t

    @abstractmethod
    def describe(self) -> dict[str, Any]:
        """JSON-able parameters including ``kind``; ``make_road(**d)`` rebuilds the road."""

    def heights(self, t_s: np.ndarray | float) -> np.ndarray:
        """Road heights under the corners FL, FR, RL, RR.

        Args:
            t_s: times in s, any shape (finite; before the start the road holds its start
                height).

        Returns:
            Heights in m, shape ``t_s.shape + (4,)``.
        """
        t = _times(t_s)
        u = self._abscissa(t.ravel())
        n = u.size
        out = np.empty((n, 4))
        if self._lag > 0.0:
            # Front and rear in one evaluation (halves the per-call overhead of small calls).
            left, right = self._track_values(np.maximum(np.concatenate([u, u - self._lag]), 0.0))
            out[:, 0], out[:, 1], out[:, 2], out[:, 3] = left[:n], right[:n], left[n:], right[n:]
        else:
            left, right = self._track_values(np.maximum(u, 0.0))
            out[:, 0], out[:, 1], out[:, 2], out[:, 3] = left, right, left, right
        return out.reshape(t.shape + (4,))


class _SpatialRoad(Road):
    """A road given as a profile in distance; front wheels at x = v t."""

    speed_mps: float

    def _abscissa(self, t: np.ndarray) -> np.ndarray:
        return self.speed_mps * t

    def profile(self, x_m: np.ndarray | float) -> np.ndarray:
        """Left and right track heights at distances ``x_m`` along the road.

        The front wheels are at ``x = v t`` and the rear wheels at ``x - wheelbase``, so
        ``heights(t)`` is ``profile(v t)`` (front) and ``profile(v t - wheelbase)`` (rear).
        Before the start (``x < 0``) the road holds its start height (0 for the generated
        roads).

        Args:
            x_m: distances along the road in m, any shape (finite).

        Returns:
            Heights in m, shape ``x_m.shape + (2,)`` (left: FL and RL, right: FR and RR).
        """
        x = np.asarray(x_m, dtype=float)
        if not np.all(np.isfinite(x)):
            raise ValueError("x_m contains non-finite distances; allowed: finite metres")
        left, right = self._track_values(np.maximum(x.ravel(), 0.0))
        return np.stack([left, right], axis=-1).reshape(x.shape + (2,))


# --------------------------------------------------------------------------- sine
class SineRoad(Road):
    """Sine road q = A sin(2 pi f t) (paper section 4, the FRF excitation).

    Without a rear delay all four corners see the same q(t). With ``rear_delay_s = tau``
    the rear corners see q(t - tau) for t >= tau and exactly 0 before (a true rest start).

    Args:
        amplitude_m: A in m, in [0, 1].
        frequency_hz: f in Hz, in (0, 1000].
        rear_delay_s: tau in s, in [0, 60], or None; see :func:`rear_delay_s`.
    """

    def __init__(self, amplitude_m: float, frequency_hz: float,
                 rear_delay_s: float | None = None) -> None:
        self.amplitude_m = check_number("amplitude_m", amplitude_m, "m", 0.0, 1.0)
        self.frequency_hz = check_number("frequency_hz", frequency_hz, "Hz", 0.0, 1000.0,
                                         lo_open=True)
        self.rear_delay_s = _rear_delay(rear_delay_s)
        self._lag = self.rear_delay_s or 0.0
        self.duration_s = None

    def _track_values(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        q = self.amplitude_m * np.sin(2.0 * np.pi * self.frequency_hz * u)
        return q, q

    def describe(self) -> dict[str, Any]:
        return {
            "kind": "sine",
            "amplitude_m": self.amplitude_m,
            "frequency_hz": self.frequency_hz,
            "rear_delay_s": self.rear_delay_s,
        }


#: Builder name of :class:`SineRoad` (kept: ``sine_road(...)`` is the class).
sine_road = SineRoad


# --------------------------------------------------------------------------- paper Eq. 9
def paper_noise_coefficient(
    coefficient: str, *, n0_cpm: float, gq_n0_m3: float, speed_mps: float
) -> float:
    """The white-noise gain b of Eq. 9, dq/dt = -2 pi f0 v q + b w(t).

    ``w`` is Gaussian white noise of unit one-sided PSD (E[w(t) w(t+s)] = delta(s) / 2).

    - ``"consistent"``: b = 2 pi n0 sqrt(G_q(n0) v), in m/s^0.5. The stationary spatial PSD
      is then G_q(n0) n0^2 / (n^2 + f0^2), i.e. G_q(n0) (n0/n)^2 in the white band.
    - ``"paper"``: b = 2 pi n0 sqrt(G_q(n0)) v, as printed in Eq. 9. Its units do not make
      q a length; numerically it is sqrt(v [m/s]) times the consistent gain, so the road is
      v times rougher in PSD (for v = 16.67 m/s: G_q = 2.7e-4 m^3 instead of 1.6e-5 m^3).
    """
    check_choice("coefficient", coefficient, ("consistent", "paper"))
    base = 2.0 * np.pi * n0_cpm * math.sqrt(gq_n0_m3)
    return base * (math.sqrt(speed_mps) if coefficient == "consistent" else speed_mps)


def paper_noise_stationary_rms_m(
    *,
    cutoff_cpm: float = 0.01,
    n0_cpm: float = 0.1,
    gq_n0_m3: float = 16e-6,
    speed_mps: float = PAPER_SPEED_MPS,
    coefficient: str = "consistent",
) -> float:
    """Stationary RMS of the Eq. 9 road in m: sqrt(b^2 / (4 a)), a = 2 pi f0 v.

    For the consistent gain this is sqrt(pi n0^2 G_q(n0) / (2 f0)) (independent of v),
    the integral of G_q(n0) n0^2 / (n^2 + f0^2) over n in [0, inf); 5.01 mm for class A.
    """
    b = paper_noise_coefficient(coefficient, n0_cpm=n0_cpm, gq_n0_m3=gq_n0_m3, speed_mps=speed_mps)
    a = 2.0 * np.pi * cutoff_cpm * speed_mps
    return math.sqrt(b * b / (4.0 * a))


class PaperNoiseRoad(Road):
    """The paper's Eq. 9 road: dq/dt = -2 pi f0 v q + b w(t) (filtered white noise).

    Defaults are the paper's: f0 = 0.01 (its "spatial cut-off frequency", cycles/m),
    v = 16.67 m/s, n0 = 0.1 cycles/m, G_q(n0) = 16e-6 m^3 (class A). ``coefficient``
    picks the gain b (:func:`paper_noise_coefficient`); the default ``"consistent"`` is the
    one whose spatial PSD equals G_q(n0)(n0/n)^2 in the white band, i.e. the class the
    paper names; ``"paper"`` is Eq. 9 as printed, v times rougher in PSD.

    The process is sampled on a grid ``dt_s`` with its exact transition
    (q_{k+1} = e^{-a dt} q_k + sigma sqrt(1 - e^{-2 a dt}) xi_k, sigma the stationary RMS),
    so the road's statistics do not depend on ``dt_s`` (white noise scaled with sqrt(dt));
    between samples the road is interpolated linearly. It is unbounded: samples are
    generated on demand in chunks of 8192 whose noise depends only on (seed, track, chunk).

    Args:
        speed_mps: v in m/s, in (0, 100].
        cutoff_cpm: f0 in cycles/m, in (0, 10].
        n0_cpm: n0 in cycles/m, in (0, 10].
        gq_n0_m3: G_q(n0) in m^3, in [0, 1].
        coefficient: ``"consistent"`` (default) or ``"paper"``.
        rear_delay_s: rear delay tau in s, [0, 60], or None (rear = front).
        dt_s: generation step in s, in [1e-6, 0.1].
        tracks: ``"identical"`` (default, one q for left and right) or ``"independent"``.
        start: ``"rest"`` (q(0) = 0, default) or ``"stationary"`` (q(0) drawn from the
            stationary law; the bus then does not start in equilibrium).
        seed: integer seed, or
        rng: a numpy Generator (one integer is drawn from it).
    """

    _CHUNK = 8192

    def __init__(
        self,
        *,
        speed_mps: float = PAPER_SPEED_MPS,
        cutoff_cpm: float = 0.01,
        n0_cpm: float = 0.1,
        gq_n0_m3: float = 16e-6,
        coefficient: str = "consistent",
        rear_delay_s: float | None = None,
        dt_s: float = 1e-3,
        tracks: str = "identical",
        start: str = "rest",
        seed: int | None = None,
        rng: np.random.Generator | None = None,
    ) -> None:
        self.speed_mps = check_number("speed_mps", speed_mps, "m/s", 0.0, 100.0, lo_open=True)
        self.cutoff_cpm = check_number("cutoff_cpm", cutoff_cpm, "cycles/m", 0.0, 10.0,
                                       lo_open=True)
        self.n0_cpm = check_number("n0_cpm", n0_cpm, "cycles/m", 0.0, 10.0, lo_open=True)
        self.gq_n0_m3 = check_number("gq_n0_m3", gq_n0_m3, "m^3", 0.0, 1.0)
        self.coefficient = check_choice("coefficient", coefficient, ("consistent", "paper"))
        self.rear_delay_s = _rear_delay(rear_delay_s)
        self.dt_s = check_number("dt_s", dt_s, "s", 1e-6, 0.1)
        self.tracks = check_choice("tracks", tracks, ("identical", "independent"))
        self.start = check_choice("start", start, ("rest", "stationary"))
        self.seed = _entropy(seed, rng)
        self._lag = self.rear_delay_s or 0.0
        self.duration_s = None

        a = 2.0 * np.pi * self.cutoff_cpm * self.speed_mps
        b = paper_noise_coefficient(
            self.coefficient, n0_cpm=self.n0_cpm, gq_n0_m3=self.gq_n0_m3, speed_mps=self.speed_mps
        )
        self.stationary_rms_m = math.sqrt(b * b / (4.0 * a))
        # Exact discretisation of the Ornstein-Uhlenbeck process: the noise term carries
        # the sqrt(1 - phi^2) ~ sqrt(2 a dt) factor, so statistics do not depend on dt.
        self._phi = math.exp(-a * self.dt_s)
        self._innov = self.stationary_rms_m * math.sqrt(-math.expm1(-2.0 * a * self.dt_s))
        n_tracks = 1 if self.tracks == "identical" else 2
        q0 = np.zeros(n_tracks)
        if self.start == "stationary":
            q0 = self.stationary_rms_m * np.random.default_rng(
                np.random.SeedSequence(self.seed, spawn_key=(2**31,))
            ).standard_normal(n_tracks)
        self._buf = np.zeros((n_tracks, 1 + self._CHUNK))
        self._buf[:, 0] = q0
        self._n = 1  # samples filled; sample k is at t = k dt
        self._chunks = 0

    def _extend_to(self, n_needed: int) -> None:
        if n_needed <= self._n:
            return
        n_chunks = -(-(n_needed - 1) // self._CHUNK)
        size = 1 + n_chunks * self._CHUNK
        if size > self._buf.shape[1]:
            new = np.zeros((self._buf.shape[0], max(size, 2 * self._buf.shape[1])))
            new[:, : self._n] = self._buf[:, : self._n]
            self._buf = new
        while self._chunks < n_chunks:
            k = self._chunks
            for trk in range(self._buf.shape[0]):
                g = np.random.default_rng(np.random.SeedSequence(self.seed, spawn_key=(trk, k)))
                xi = g.standard_normal(self._CHUNK)
                q_prev = self._buf[trk, self._n - 1]
                # AR(1) recursion q_j = phi q_{j-1} + innov xi_j (lfilter, direct form II
                # transposed: the initial state is phi q_prev).
                seg, _ = signal.lfilter(
                    [self._innov], [1.0, -self._phi], xi, zi=[self._phi * q_prev]
                )
                self._buf[trk, self._n : self._n + self._CHUNK] = seg
            self._n += self._CHUNK
            self._chunks += 1

    def _track_values(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if u.size == 0:
            z = np.zeros(0)
            return z, z
        k = u / self.dt_s
        self._extend_to(int(np.max(k)) + 2)
        i = np.minimum(k.astype(np.int64), self._n - 2)
        w = k - i
        vals = self._buf[:, i] * (1.0 - w) + self._buf[:, i + 1] * w
        return (vals[0], vals[0]) if vals.shape[0] == 1 else (vals[0], vals[1])

    def samples(self, duration_s: float) -> np.ndarray:
        """The generated samples q(k dt) for k dt <= duration_s, shape (n_tracks, K)."""
        n = int(math.floor(duration_s / self.dt_s + 1e-9)) + 1
        self._extend_to(n)
        return self._buf[:, :n].copy()

    def describe(self) -> dict[str, Any]:
        return {
            "kind": "paper-noise",
            "speed_mps": self.speed_mps,
            "cutoff_cpm": self.cutoff_cpm,
            "n0_cpm": self.n0_cpm,
            "gq_n0_m3": self.gq_n0_m3,
            "coefficient": self.coefficient,
            "rear_delay_s": self.rear_delay_s,
            "dt_s": self.dt_s,
            "tracks": self.tracks,
            "start": self.start,
            "seed": self.seed,
        }


#: Builder name of :class:`PaperNoiseRoad` (kept: ``paper_noise_road(...)`` is the class).
paper_noise_road = PaperNoiseRoad


# --------------------------------------------------------------------------- ISO 8608
def iso8608_rms_m(iso_class: str, band_cpm: tuple[float, float] = ISO8608_BAND_CPM) -> float:
    """RMS height in m of an ISO 8608 class over a spatial band [n1, n2] (cycles/m).

    sigma^2 = integral of G_d(n0) (n/n0)^-2 dn = G_d(n0) n0^2 (1/n1 - 1/n2).
    """
    gd = ISO8608_GD_N0_M3[check_choice("iso_class", iso_class, tuple(ISO8608_GD_N0_M3))]
    n1, n2 = band_cpm
    return math.sqrt(gd * ISO8608_N0_CPM**2 * (1.0 / n1 - 1.0 / n2))


@functools.lru_cache(maxsize=64)
def _iso8608_bin_amplitudes(iso_class: str, m: int, length_m: float, n1: float,
                            n2: float) -> tuple[np.ndarray, np.ndarray]:
    """Bins with power and their cosine amplitudes (FFT scale) of an ISO 8608 road.

    The power of bin ``k`` is the exact integral of ``G_d(n) = G_d(n0) (n/n0)^-2`` over
    ``[(k - 1/2) dn, (k + 1/2) dn]`` clipped to the band ``[n1, n2]`` (``dn = 1/length``),
    zero for the mean and the Nyquist bin; the amplitude is ``sqrt(2 power) m / 2``.
    Depends only on its arguments, so it is computed once per road class and grid (cached;
    the arrays are read-only).

    Returns:
        ``(band, amplitude)``: indices of the bins with power and their amplitudes.
    """
    gd = ISO8608_GD_N0_M3[iso_class] * ISO8608_N0_CPM**2  # G_d(n) = gd / n^2
    dn = 1.0 / length_m
    k = np.arange(m // 2 + 1)
    lo = np.clip((k - 0.5) * dn, n1, n2)
    hi = np.clip((k + 0.5) * dn, n1, n2)
    power = np.zeros(k.size)
    nz = hi > lo
    power[nz] = gd * (1.0 / lo[nz] - 1.0 / hi[nz])  # integral of G_d over the bin, m^2
    power[0] = 0.0
    if m % 2 == 0:
        power[-1] = 0.0
    amp = np.sqrt(2.0 * power) * (m / 2.0)  # cosine amplitude (mean square), FFT scale
    band = np.flatnonzero(amp)
    a_band = amp[band]
    band.flags.writeable = False
    a_band.flags.writeable = False
    return band, a_band


class Iso8608Road(_SpatialRoad):
    """ISO 8608 class road: G_d(n) = G_d(n0) (n/n0)^-2 over ``band_cpm``, n0 = 0.1 cycles/m.

    Spatial profile of period ``length_m`` built as a harmonic sum at n_k = k / L on a grid
    of spacing ``dx_m`` by inverse FFT: every bin gets the exact band power of G_d over
    [n_k - dn/2, n_k + dn/2] intersected with the band, as a cosine of random phase. Over one
    period the mean square is then exactly G_d(n0) n0^2 (1/n1 - 1/n2) (:func:`iso8608_rms_m`).
    Between grid points the profile is interpolated linearly: a component at n keeps
    sinc^2(n dx) of its amplitude, so with the default dx = 1/(32 n_max) the top frequency
    n_max loses 1 - sinc^2(1/32) = 0.32 % of its amplitude (0.63 % of its mean square); the
    whole band's mean square, most of it at low frequencies, loses 2.5e-5 (tested;
    ``benchmarks/bench_roads.py`` prints both). The road repeats after ``length_m`` (120 s
    at 16.67 m/s with the default 2000 m) and is unbounded.

    Front wheels are at x = v t, rear at x - wheelbase. The profile is faded in with
    0.5 (1 - cos(pi x / ramp_length_m)) for x < ramp_length_m, so it starts at 0.

    Rear tracks: a bus's rear wheels do not run in its front wheels' tracks when the track
    widths differ (Table 1: 1.744 m front, 1.529 m rear: each rear wheel 0.1075 m inboard).
    With ``rear_track_offset_m = delta > 0`` each rear wheel has its own profile, correlated
    with its front wheel's by the coherence of two parallel lines ``delta`` apart on an
    isotropic road with this PSD (exponent 2; Robson 1979, "Road surface description and
    vehicle response", Int. J. Vehicle Design 1(1))::

        gamma(n) = x K_1(x),   x = 2 pi n delta     (K_1: modified Bessel, second kind)

    per frequency bin: ``rear = gamma front + sqrt(1 - gamma^2) W`` with ``W`` an
    independent profile of the same PSD (phases from the seed's child stream
    ``SeedSequence(seed, spawn_key=(5,))``, so the front tracks do not depend on
    ``delta``). gamma is 1 at low frequency (0.99 at 0.1 cycles/m for delta = 0.1075 m) and
    0.30 at the band's top (2.83 cycles/m). ``delta = 0`` (the default): the rear wheels
    run in the front tracks, exactly :meth:`profile` ``wheelbase`` behind.

    Args:
        iso_class: "A" ... "H".
        speed_mps: v in m/s, in (0, 100].
        wheelbase_m: rear lag in m, in [0, 100] (0: rear = front); default the paper's 8.85.
        length_m: period L in m, in [10 / n_min, 1e6].
        band_cpm: (n_min, n_max) in cycles/m, 1e-4 <= n_min < n_max <= 100.
        dx_m: grid step in m, in (0, 1 / (8 n_max)]; default 1 / (32 n_max) (adjusted down so
            that L / dx is an FFT-friendly integer).
        tracks: "independent" (default), "identical", or "coherent" (right track
            sqrt(gamma) left + sqrt(1 - gamma) independent, per frequency).
        coherence: gamma(n) for "coherent": a float in [0, 1] or a callable of n (cycles/m,
            array) returning values in [0, 1].
        ramp_length_m: fade-in length in m, in [0, length_m].
        rear_track_offset_m: lateral offset delta of the rear wheels from the front tracks,
            m, in [0, 5] (0: the rear wheels in the front tracks).
        seed: integer seed, or
        rng: a numpy Generator (one integer is drawn from it).
        _synthesize: private; :func:`iso8608_roads` builds many roads without their
            profile and synthesises them together.
    """

    def __init__(
        self,
        iso_class: str = "A",
        *,
        speed_mps: float = PAPER_SPEED_MPS,
        wheelbase_m: float = PAPER_WHEELBASE_M,
        length_m: float = 2000.0,
        band_cpm: tuple[float, float] | list[float] = ISO8608_BAND_CPM,
        dx_m: float | None = None,
        tracks: str = "independent",
        coherence: float | Callable[[np.ndarray], np.ndarray] = 1.0,
        ramp_length_m: float = 20.0,
        rear_track_offset_m: float = 0.0,
        seed: int | None = None,
        rng: np.random.Generator | None = None,
        _synthesize: bool = True,
    ) -> None:
        self.iso_class = check_choice("iso_class", iso_class, tuple(ISO8608_GD_N0_M3))
        self.speed_mps = check_number("speed_mps", speed_mps, "m/s", 0.0, 100.0, lo_open=True)
        self.wheelbase_m = check_number("wheelbase_m", wheelbase_m, "m", 0.0, 100.0)
        if not isinstance(band_cpm, tuple | list) or len(band_cpm) != 2:
            raise ValueError(f"band_cpm={band_cpm!r} must be a pair (n_min, n_max) in cycles/m")
        n1 = check_number("band_cpm[0]", band_cpm[0], "cycles/m", 1e-4, 100.0)
        n2 = check_number("band_cpm[1]", band_cpm[1], "cycles/m", n1, 100.0, lo_open=True)
        self.band_cpm = (n1, n2)
        self.length_m = check_number("length_m", length_m, "m", 10.0 / n1, 1e6)
        dx_max = 1.0 / (8.0 * n2)
        if dx_m is None:
            dx_m = 1.0 / (32.0 * n2)
        dx_target = check_number("dx_m", dx_m, "m", 0.0, dx_max, lo_open=True)
        if self.length_m / dx_target > _MAX_GRID_POINTS:
            raise ValueError(
                f"length_m / dx_m = {self.length_m / dx_target:.3g} grid points exceeds the "
                f"allowed maximum {_MAX_GRID_POINTS}; shorten length_m or enlarge dx_m"
            )
        self.tracks = check_choice("tracks", tracks, ("independent", "identical", "coherent"))
        if callable(coherence):
            self.coherence = coherence
        else:
            self.coherence = check_number("coherence", coherence, "", 0.0, 1.0)
        self.ramp_length_m = check_number("ramp_length_m", ramp_length_m, "m", 0.0, self.length_m)
        self.rear_track_offset_m = check_number("rear_track_offset_m", rear_track_offset_m,
                                                "m", 0.0, 5.0)
        self.seed = _entropy(seed, rng)
        self._lag = self.wheelbase_m
        self.duration_s = None

        m = sp_fft.next_fast_len(int(math.ceil(self.length_m / dx_target)), real=True)
        self.dx_m = self.length_m / m
        self.n_grid = m
        if _synthesize:  # (iso8608_roads synthesises many roads together instead)
            _synthesize_iso8608([self])

    def _set_profile(self, z_left: np.ndarray, z_right: np.ndarray,
                     x: np.ndarray | None = None, rear: tuple[np.ndarray, np.ndarray] | None
                     = None) -> None:
        """Store the periodic profile, with its first point repeated at x = L (and the rear
        tracks' when they are offset)."""
        m = self.n_grid
        self._x = np.arange(m + 1) * self.dx_m if x is None else x
        z = np.empty((2 if rear is None else 4, m + 1))
        z[0, :m], z[1, :m] = z_left, z_right
        if rear is not None:
            z[2, :m], z[3, :m] = rear
        z[:, m] = z[:, 0]
        self._z = z

    def _track_values(self, u: np.ndarray, rows: tuple[int, int] = (0, 1)
                      ) -> tuple[np.ndarray, np.ndarray]:
        # within the first period the modulo is u itself (fmod is exact): skip its cost
        xm = u if u.size and u.max() < self.length_m else np.mod(u, self.length_m)
        left = np.interp(xm, self._x, self._z[rows[0]])
        right = left if self.tracks == "identical" else np.interp(xm, self._x,
                                                                   self._z[rows[1]])
        if self.ramp_length_m > 0.0:
            r = np.minimum(u / self.ramp_length_m, 1.0)
            ramp = 0.5 * (1.0 - np.cos(np.pi * r))
            left, right = left * ramp, right * ramp
        return left, right

    def heights(self, t_s: np.ndarray | float) -> np.ndarray:
        if self.rear_track_offset_m == 0.0:
            return super().heights(t_s)
        t = _times(t_s)
        u = self._abscissa(t.ravel())
        out = np.empty((u.size, 4))
        out[:, 0], out[:, 1] = self._track_values(np.maximum(u, 0.0))
        out[:, 2], out[:, 3] = self._track_values(np.maximum(u - self._lag, 0.0), (2, 3))
        return out.reshape(t.shape + (4,))

    heights.__doc__ = Road.heights.__doc__

    def rear_profile(self, x_m: np.ndarray | float) -> np.ndarray:
        """Left and right *rear* track heights at distances ``x_m`` along the road.

        The road under the rear wheels when they are at ``x`` (they are at ``v t -
        wheelbase``): :meth:`profile` itself with ``rear_track_offset_m = 0``, the offset
        tracks' otherwise.

        Returns:
            Heights in m, shape ``x_m.shape + (2,)`` (left: RL, right: RR).
        """
        if self.rear_track_offset_m == 0.0:
            return self.profile(x_m)
        x = np.asarray(x_m, dtype=float)
        if not np.all(np.isfinite(x)):
            raise ValueError("x_m contains non-finite distances; allowed: finite metres")
        left, right = self._track_values(np.maximum(x.ravel(), 0.0), (2, 3))
        return np.stack([left, right], axis=-1).reshape(x.shape + (2,))

    @property
    def rms_m(self) -> float:
        """Analytic RMS of the generated band, m (exact over one period, ramp excluded)."""
        return iso8608_rms_m(self.iso_class, self.band_cpm)

    def describe(self) -> dict[str, Any]:
        coh = self.coherence
        return {
            "kind": "iso8608",
            "iso_class": self.iso_class,
            "speed_mps": self.speed_mps,
            "wheelbase_m": self.wheelbase_m,
            "length_m": self.length_m,
            "band_cpm": list(self.band_cpm),
            "dx_m": self.dx_m,
            "tracks": self.tracks,
            "coherence": coh if not callable(coh) else getattr(coh, "__name__", repr(coh)),
            "ramp_length_m": self.ramp_length_m,
            "rear_track_offset_m": self.rear_track_offset_m,
            "seed": self.seed,
        }


def rear_track_coherence(n_cpm: np.ndarray, offset_m: float) -> np.ndarray:
    """Coherence of two parallel tracks ``offset_m`` apart on an isotropic ISO 8608 road.

    ``gamma(n) = x K_1(x)``, ``x = 2 pi n delta`` (Robson 1979, PSD exponent 2): 1 at
    ``n = 0`` or ``delta = 0``, falling towards 0 as ``n delta`` grows.

    Example:
        >>> rear_track_coherence(np.array([0.0, 0.1, 2.83]), 0.1075).round(3).tolist()
        [1.0, 0.992, 0.301]
    """
    from scipy import special

    n = np.asarray(n_cpm, dtype=float)
    x = 2.0 * np.pi * np.abs(n) * float(offset_m)
    out = np.ones_like(x)
    pos = x > 0
    out[pos] = x[pos] * special.k1(x[pos])
    return out


#: Builder name of :class:`Iso8608Road` (kept: ``iso8608_road(...)`` is the class).
iso8608_road = Iso8608Road


def iso8608_roads(
    iso_classes: Sequence[str],
    *,
    speeds_mps: Sequence[float],
    seeds: Sequence[int | None],
    wheelbase_m: float = PAPER_WHEELBASE_M,
    length_m: float = 2000.0,
    band_cpm: tuple[float, float] | list[float] = ISO8608_BAND_CPM,
    dx_m: float | None = None,
    tracks: str = "independent",
    coherence: float | Callable[[np.ndarray], np.ndarray] = 1.0,
    ramp_length_m: float = 20.0,
    rear_track_offset_m: float = 0.0,
    workers: int | None = None,
) -> list[Iso8608Road]:
    """Many ISO 8608 roads at once, each the road :func:`iso8608_road` gives.

    Road ``i`` is ``iso8608_road(iso_classes[i], speed_mps=speeds_mps[i],
    seed=seeds[i], ...)`` with the shared keyword arguments, bit for bit. The synthesis is
    batched (the complex exponentials of a chunk of roads in one call, one inverse FFT for
    all its tracks) and the chunks run on ``workers`` threads (the large NumPy and FFT calls
    release the GIL). What that saves is measured by ``benchmarks/bench_roads.py``
    (docs/roads.md), not stated here.

    Args:
        iso_classes: class of each road ("A" ... "H").
        speeds_mps: speed of each road, m/s (same length).
        seeds: integer seed of each road (``None``: fresh entropy for that road).
        wheelbase_m, length_m, band_cpm, dx_m, tracks, coherence, ramp_length_m,
            rear_track_offset_m: as for :func:`iso8608_road`, shared by all roads.
        workers: threads that synthesise the roads (default 1); the roads do not depend on
            it.

    Raises:
        ValueError: sequences of different lengths, or any argument
            :func:`iso8608_road` rejects (named).
    """
    classes, speeds, seed_list = list(iso_classes), list(speeds_mps), list(seeds)
    if not len(classes) == len(speeds) == len(seed_list):
        raise ValueError(f"iso8608_roads: got {len(classes)} iso_classes, {len(speeds)} "
                         f"speeds_mps and {len(seed_list)} seeds; they must be equally long")
    roads = [Iso8608Road(iso_class=c, speed_mps=v, wheelbase_m=wheelbase_m, length_m=length_m,
                         band_cpm=band_cpm, dx_m=dx_m, tracks=tracks, coherence=coherence,
                         ramp_length_m=ramp_length_m, rear_track_offset_m=rear_track_offset_m,
                         seed=sd, rng=None, _synthesize=False)
             for c, v, sd in zip(classes, speeds, seed_list, strict=True)]
    nw = 1 if workers is None else check_count("workers", workers)
    nw = min(nw, len(roads))
    if nw <= 1:
        if roads:
            _synthesize_iso8608(roads)
        return roads
    # the synthesis is large NumPy / FFT operations that release the GIL: one chunk of
    # roads per thread (each road's profile does not depend on its chunk)
    chunks = [roads[i::nw] for i in range(nw)]
    with ThreadPoolExecutor(nw) as pool:
        list(pool.map(_synthesize_iso8608, chunks))
    return roads


def _synthesize_iso8608(roads: list[Iso8608Road]) -> None:
    """Random-phase harmonic profiles of roads that share grid, band and tracks.

    Each bin's amplitude is from its exact band power (:func:`_iso8608_bin_amplitudes`),
    its phases (one per track) uniform from the road's seed. The phases of all bins are
    drawn (the random stream does not depend on the band); the complex exponentials are
    made only for the band's bins (a fifth of them for the env's roads). Every operation is
    elementwise or per FFT row, so a road's profile does not depend on which roads it is
    synthesised with.
    """
    r0 = roads[0]
    m, length, band_cpm, tracks = r0.n_grid, r0.length_m, r0.band_cpm, r0.tracks
    offset = r0.rear_track_offset_m
    for r in roads:
        if (r.n_grid, r.length_m, r.band_cpm, r.tracks, r.rear_track_offset_m) \
                != (m, length, band_cpm, tracks, offset) \
                or r.coherence is not r0.coherence and r.coherence != r0.coherence:
            raise ValueError("roads synthesised together must share length, grid, band, "
                             "tracks, coherence and rear track offset")
    n, k_size = len(roads), m // 2 + 1
    amps = [_iso8608_bin_amplitudes(r.iso_class, m, length, *band_cpm) for r in roads]
    band = amps[0][0]  # the same bins for every class: the class only scales the power
    nb = band.size
    amp = np.empty((2, n, nb))
    phase = np.empty((2, n, nb))
    for i, r in enumerate(roads):
        g = np.random.default_rng(r.seed)
        amp[:, i] = amps[i][1]
        phase[0, i] = g.uniform(0.0, 2.0 * np.pi, k_size)[band]  # left track
        phase[1, i] = g.uniform(0.0, 2.0 * np.pi, k_size)[band]  # the other draw
    spec = np.zeros((2, n, k_size), complex)
    spec[:, :, band] = amp * np.exp(1j * phase)
    f = np.arange(k_size) * (1.0 / length)
    gam = None
    if tracks == "coherent":
        coh = r0.coherence
        gam = coh(f) if callable(coh) else np.full(k_size, coh)
        gam = np.asarray(gam, dtype=float)
        if gam.shape != f.shape or np.any(~np.isfinite(gam)) or np.any(gam < 0) \
                or np.any(gam > 1):
            raise ValueError("coherence(n) must return finite values in [0, 1] per frequency")
        for i in range(n):
            spec[1, i] = np.sqrt(gam) * spec[0, i] + np.sqrt(1.0 - gam) * spec[1, i]
    rows = spec[:1] if tracks == "identical" else spec
    if offset > 0.0:
        # the rear tracks: gamma front + sqrt(1 - gamma^2) W, W independent profiles with the
        # same PSD and the same left-right relation, phases from the seed's child stream
        g_rear = rear_track_coherence(f[band], offset)
        w_phase = np.empty((2, n, nb))
        for i, r in enumerate(roads):
            g = np.random.default_rng(np.random.SeedSequence(r.seed, spawn_key=(5,)))
            w_phase[0, i] = g.uniform(0.0, 2.0 * np.pi, k_size)[band]
            w_phase[1, i] = g.uniform(0.0, 2.0 * np.pi, k_size)[band]
        w = np.zeros((2, n, k_size), complex)
        w[:, :, band] = amp * np.exp(1j * w_phase)
        if gam is not None:
            w[1] = np.sqrt(gam) * w[0] + np.sqrt(1.0 - gam) * w[1]
        rear = np.zeros((2, n, k_size), complex)
        rear[:, :, band] = (g_rear * spec[:, :, band]
                            + np.sqrt(1.0 - g_rear**2) * w[:, :, band])
        rows = np.concatenate([rows, rear[:1] if tracks == "identical" else rear])
    z = sp_fft.irfft(rows.reshape(-1, k_size), m).reshape(rows.shape[:2] + (m,))
    x = np.arange(m + 1) * r0.dx_m
    x.flags.writeable = False
    nf = 1 if tracks == "identical" else 2  # front rows
    for i, r in enumerate(roads):
        back = None if offset == 0.0 else (z[nf, i], z[-1, i])
        r._set_profile(z[0, i], z[nf - 1, i], x, back)


# --------------------------------------------------------------------------- bump
class BumpRoad(_SpatialRoad):
    """A single (1 - cos) bump: q(x) = h/2 (1 - cos(2 pi (x - x0) / L)) for x0 <= x <= x0 + L.

    Front wheels meet it at t = x0 / v, rear wheels wheelbase / v later.

    Args:
        height_m: h in m, in [-1, 1] (negative: a pothole).
        length_m: L in m, in (0, 100].
        position_m: x0 in m, in [0, 1e6], or
        time_s: the time the front wheels reach the bump, in [0, 3600] s (x0 = v t).
            Neither given: time_s = 1 s.
        speed_mps: v in m/s, in (0, 100].
        wheelbase_m: rear lag in m, in [0, 100].
        side: "both" (default), "left" (FL, RL) or "right" (FR, RR).
    """

    def __init__(
        self,
        height_m: float,
        length_m: float,
        *,
        position_m: float | None = None,
        time_s: float | None = None,
        speed_mps: float = PAPER_SPEED_MPS,
        wheelbase_m: float = PAPER_WHEELBASE_M,
        side: str = "both",
    ) -> None:
        self.height_m = check_number("height_m", height_m, "m", -1.0, 1.0)
        self.length_m = check_number("length_m", length_m, "m", 0.0, 100.0, lo_open=True)
        self.speed_mps = check_number("speed_mps", speed_mps, "m/s", 0.0, 100.0, lo_open=True)
        self.wheelbase_m = check_number("wheelbase_m", wheelbase_m, "m", 0.0, 100.0)
        self.side = check_choice("side", side, ("both", "left", "right"))
        if position_m is not None and time_s is not None:
            raise ValueError("give either position_m or time_s for the bump, not both")
        if position_m is None:
            t0 = 1.0 if time_s is None else check_number("time_s", time_s, "s", 0.0, 3600.0)
            position_m = self.speed_mps * t0
        self.position_m = check_number("position_m", position_m, "m", 0.0, 1e6)
        self._lag = self.wheelbase_m
        self.duration_s = None

    def _track_values(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s = (u - self.position_m) / self.length_m
        inside = (s >= 0.0) & (s <= 1.0)
        q = np.where(inside, 0.5 * self.height_m * (1.0 - np.cos(2.0 * np.pi * s)), 0.0)
        zero = np.zeros_like(q)
        if self.side == "left":
            return q, zero
        if self.side == "right":
            return zero, q
        return q, q

    @property
    def rear_clear_time_s(self) -> float:
        """Time in s at which the rear wheels leave the bump."""
        return (self.position_m + self.length_m + self.wheelbase_m) / self.speed_mps

    def describe(self) -> dict[str, Any]:
        return {
            "kind": "bump",
            "height_m": self.height_m,
            "length_m": self.length_m,
            "position_m": self.position_m,
            "speed_mps": self.speed_mps,
            "wheelbase_m": self.wheelbase_m,
            "side": self.side,
        }


#: Builder name of :class:`BumpRoad` (kept: ``bump_road(...)`` is the class).
bump_road = BumpRoad


# --------------------------------------------------------------------------- CSV
_CSV_ABSCISSAE = ("time_s", "distance_m")
_CSV_HEIGHTS = (("height_m",), ("height_left_m", "height_right_m"))


class CsvRoad(Road):
    """A road profile from a CSV file, interpolated linearly.

    Accepted headers (exactly, first row): ``time_s,height_m``, ``distance_m,height_m``,
    ``time_s,height_left_m,height_right_m``, ``distance_m,height_left_m,height_right_m``.
    The abscissa (s or m, >= 0) must increase strictly; heights in m, |h| <= 10. One
    ``height_m`` column is used for both tracks. Before the first row and after the last the
    road holds the first / last height. Front wheels at t (time files) or x = v t (distance
    files); the rear lags by ``rear_delay_s`` or ``wheelbase_m / speed_mps`` (none: 0).

    Args:
        path: the CSV file.
        speed_mps: v in m/s, in (0, 100] (distance files and wheelbase lag).
        wheelbase_m: rear lag in m, in [0, 100], or
        rear_delay_s: rear lag in s, in [0, 60].

    Raises:
        ValueError: not UTF-8 text, wrong header, column count, non-number, NaN/inf,
            negative or non-increasing abscissa, fewer than 2 rows (message names file, row,
            column or byte, value).
        FileNotFoundError: no such file.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        speed_mps: float = PAPER_SPEED_MPS,
        wheelbase_m: float | None = None,
        rear_delay_s: float | None = None,
    ) -> None:
        self.path = os.fspath(path)
        self.speed_mps = check_number("speed_mps", speed_mps, "m/s", 0.0, 100.0, lo_open=True)
        if wheelbase_m is not None and rear_delay_s is not None:
            raise ValueError("give either wheelbase_m or rear_delay_s for a CSV road, not both")
        self.wheelbase_m = (
            None if wheelbase_m is None
            else check_number("wheelbase_m", wheelbase_m, "m", 0.0, 100.0)
        )
        self.rear_delay_s = _rear_delay(rear_delay_s)
        self.abscissa, self._u, self._q = _read_profile_csv(self.path)
        delay = (
            self.rear_delay_s
            if self.rear_delay_s is not None
            else (self.wheelbase_m or 0.0) / self.speed_mps
        )
        if self.abscissa == "time_s":
            self._lag = delay
            self.duration_s = float(self._u[-1])
        else:
            self._lag = delay * self.speed_mps
            self.duration_s = float(self._u[-1]) / self.speed_mps

    def _abscissa(self, t: np.ndarray) -> np.ndarray:
        return t if self.abscissa == "time_s" else self.speed_mps * t

    def _track_values(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        left = np.interp(u, self._u, self._q[0])
        right = left if self._q.shape[0] == 1 else np.interp(u, self._u, self._q[1])
        return left, right

    def describe(self) -> dict[str, Any]:
        return {
            "kind": "csv",
            "path": self.path,
            "speed_mps": self.speed_mps,
            "wheelbase_m": self.wheelbase_m,
            "rear_delay_s": self.rear_delay_s,
        }


def _read_profile_csv(path: str) -> tuple[str, np.ndarray, np.ndarray]:
    """Parse and validate a profile CSV; returns (abscissa name, u (K,), heights (tracks, K))."""
    allowed = [",".join((a, *h)) for a in _CSV_ABSCISSAE for h in _CSV_HEIGHTS]
    with io.StringIO(read_text(path), newline="") as fh:  # UTF-8; else names file and row
        rows = list(csv.reader(fh))
    if not rows:
        raise ValueError(f"{path}: empty file; expected a header, one of {allowed}")
    header = [c.strip() for c in rows[0]]
    if ",".join(header) not in allowed:
        raise ValueError(
            f"{path}: row 1: header {','.join(header)!r} is not one of the allowed headers "
            f"{allowed}"
        )
    data = []
    for line_no, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != len(header):
            raise ValueError(
                f"{path}: row {line_no}: {len(row)} columns, expected {len(header)} ({header})"
            )
        vals = []
        for col, cell in zip(header, row, strict=True):
            try:
                v = float(cell)
            except ValueError:
                raise ValueError(
                    f"{path}: row {line_no}, column {col}: value {cell!r} is not a number"
                ) from None
            if not math.isfinite(v):
                raise ValueError(
                    f"{path}: row {line_no}, column {col}: value {cell!r} is not finite; "
                    f"allowed: finite numbers"
                )
            unit = "s" if col == "time_s" else "m"
            if col in _CSV_ABSCISSAE and v < 0:
                raise ValueError(
                    f"{path}: row {line_no}, column {col}: value {v!r} {unit} is outside the "
                    f"allowed range [0, inf) {unit}"
                )
            if col not in _CSV_ABSCISSAE and abs(v) > 10.0:
                raise ValueError(
                    f"{path}: row {line_no}, column {col}: value {v!r} m is outside the "
                    f"allowed range [-10, 10] m"
                )
            vals.append(v)
        if data and vals[0] <= data[-1][0]:
            raise ValueError(
                f"{path}: row {line_no}, column {header[0]}: value {vals[0]!r} is not greater "
                f"than the previous row's {data[-1][0]!r}; the abscissa must increase strictly"
            )
        data.append(vals)
    if len(data) < 2:
        raise ValueError(f"{path}: {len(data)} data rows; at least 2 are required")
    arr = np.array(data)
    return header[0], arr[:, 0], arr[:, 1:].T.copy()


#: Builder name of :class:`CsvRoad` (kept: ``csv_road(...)`` is the class).
csv_road = CsvRoad


# --------------------------------------------------------------------------- factory
#: The road classes by kind (``describe()["kind"]``, the CLI's ``--road``).
ROAD_KINDS: dict[str, type[Road]] = {
    "sine": SineRoad,
    "paper-noise": PaperNoiseRoad,
    "iso8608": Iso8608Road,
    "bump": BumpRoad,
    "csv": CsvRoad,
}


def make_road(kind: str, **params: Any) -> Road:
    """Build a road by name (for the CLI and for ``describe()`` round trips).

    Args:
        kind: one of ``"sine"``, ``"paper-noise"``, ``"iso8608"``, ``"bump"``, ``"csv"``.
        **params: the class's keyword arguments (see each class).

    Raises:
        ValueError: unknown kind, unknown or missing parameter, or a bad value.
    """
    if kind not in ROAD_KINDS:
        raise ValueError(f"road kind {kind!r} is unknown; known kinds: {list(ROAD_KINDS)}")
    cls = ROAD_KINDS[kind]
    parameters = {n: p for n, p in inspect.signature(cls).parameters.items()
                  if not n.startswith("_")}
    names = list(parameters)
    unknown = [p for p in params if p not in parameters]
    if unknown:
        raise ValueError(
            f"road kind {kind!r}: unknown parameter(s) {unknown}; allowed parameters: {names}"
        )
    missing = [
        n
        for n, p in parameters.items()
        if p.default is inspect.Parameter.empty and n not in params
    ]
    if missing:
        raise ValueError(f"road kind {kind!r}: missing required parameter(s) {missing}")
    if "band_cpm" in params and isinstance(params["band_cpm"], list):
        params = {**params, "band_cpm": tuple(params["band_cpm"])}
    return cls(**params)
