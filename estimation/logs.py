"""CAN / telematics log format: reading, validation, writing and preprocessing.

Format (CSV, exact header)::

    time_s,speed_mps,motor_torque_nm,brake,accel_mps2[,mass_kg]

``time_s`` seconds from the log start (strictly increasing; a jump of more than 1.5 sample
periods is a *gap*), ``speed_mps`` >= 0, ``motor_torque_nm`` integer (negative in
regeneration), ``brake`` 0/1, ``accel_mps2`` the longitudinal accelerometer, ``mass_kg``
(optional, labelled logs) constant within a log.

The file is UTF-8 text (a byte-order mark is accepted); a file in another encoding is a
``ValueError`` naming the file, the row and the byte (:func:`busuq.utils.textio.read_text`).
Every validation error is a ``ValueError`` naming the file, row (1-based line number in the
file, the header is row 1), column, value and rule.

Preprocessing removes samples only by these documented rules, and counts each:

* ``standstill``: speed below ``min_speed_mps`` (default 1.0 m/s; the speed reads 0 below
  about 1 km/h anyway and regeneration fades at walking speed);
* ``braking``: ``brake == 1`` while moving (the mechanical brake force is not logged);
* ``gap``: the first and last sample of every gap-free block (dv/dt needs both neighbours);
* ``short_run``: valid runs shorter than the smoothing window (too short to smooth).

Nothing is interpolated, and no derivative or filter spans a gap.
"""

from __future__ import annotations

import csv
import io
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from busuq.estimation.bus import (
    NOMINAL,
    BusSpec,
    aero_force_n,
    rolling_coefficient,
    tractive_force_n,
)
from busuq.utils.atomic import atomic_open
from busuq.utils.textio import read_text
from busuq.utils.validation import MASS_RANGE_KG

HEADER = ("time_s", "speed_mps", "motor_torque_nm", "brake", "accel_mps2")
MASS_COLUMN = "mass_kg"
#: At least this many seconds of valid driving (moving, brake released) are required.
MIN_VALID_DRIVING_S = 120.0


@dataclass
class Log:
    """One log as arrays of shape (n,).

    Attributes:
        time_s: sample times in s from the log start, strictly increasing.
        speed_mps: vehicle speed in m/s.
        motor_torque_nm: logged motor torque in N m (integer valued).
        brake: mechanical-brake flag, 0 or 1.
        accel_mps2: longitudinal accelerometer in m/s^2.
        mass_kg: label (constant per log) or None.
        source: file name or a description, used in error messages.
        mass_timeline_kg: optional true mass per sample (simulated telematics), shape (n,).
        meta: optional truth of simulated logs (``variation``, ``conditions``).
    """

    time_s: np.ndarray
    speed_mps: np.ndarray
    motor_torque_nm: np.ndarray
    brake: np.ndarray
    accel_mps2: np.ndarray
    mass_kg: float | None = None
    source: str = "<memory>"
    mass_timeline_kg: np.ndarray | None = None
    meta: dict | None = None

    def __len__(self) -> int:
        return int(self.time_s.shape[0])

    @property
    def duration_s(self) -> float:
        """Time from the first to the last sample in s."""
        return float(self.time_s[-1] - self.time_s[0]) if len(self) else 0.0

    def true_mean_mass_kg(self) -> float | None:
        """Time-weighted mean true mass (the per-trip truth), or the label, or None."""
        if self.mass_timeline_kg is not None:
            return float(np.mean(self.mass_timeline_kg))
        return self.mass_kg


def _err(source: str, row: int | str, column: str, value: object, rule: str) -> ValueError:
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(row, np.generic):
        row = row.item()
    return ValueError(f"{source}: row {row}, column {column}, value {value!r}: {rule}")


def read_log(path: str | os.PathLike) -> Log:
    """Read and validate one CSV log.

    Raises:
        FileNotFoundError: if the file does not exist.
        ValueError: not UTF-8 text, header mismatch, non-numeric or non-finite cell, time not
            strictly increasing, negative speed, non-integer torque, brake not 0/1, mass not
            constant or out of range, too few rows; the message names file, row, column (or
            byte), value, rule.
    """
    p = Path(path)
    src = str(p)
    with io.StringIO(read_text(p), newline="") as fh:
        reader = csv.reader(fh)
        try:
            header = next(reader)
        except StopIteration:
            raise _err(
                src, 1, "<header>", "", "empty file, expected header " + ",".join(HEADER)
            ) from None
        header = [h.strip() for h in header]
        has_mass = tuple(header) == (*HEADER, MASS_COLUMN)
        if tuple(header) != HEADER and not has_mass:
            for i, name in enumerate(header):
                expected = (*HEADER, MASS_COLUMN)[i] if i < len(HEADER) + 1 else "<none>"
                if i >= len(HEADER) + 1 or name != expected:
                    raise _err(src, 1, f"#{i + 1}", name, f"header mismatch, expected {expected!r}")
            raise _err(
                src,
                1,
                "<header>",
                ",".join(header),
                "header mismatch, expected " + ",".join(HEADER) + "[,mass_kg]",
            )
        columns = list(header)
        ncol = len(columns)
        rows: list[list[float]] = []
        linenos: list[int] = []
        for lineno, row in enumerate(reader, start=2):
            if not row or all(not c.strip() for c in row):
                continue
            if len(row) != ncol:
                raise _err(
                    src, lineno, "<row>", ",".join(row), f"expected {ncol} cells, got {len(row)}"
                )
            vals = []
            for name, cell in zip(columns, row, strict=True):
                try:
                    x = float(cell)
                except ValueError:
                    raise _err(src, lineno, name, cell, "non-numeric cell") from None
                if not math.isfinite(x):
                    raise _err(src, lineno, name, cell, "NaN or infinite value")
                vals.append(x)
            rows.append(vals)
            linenos.append(lineno)
    if len(rows) < 3:
        raise _err(
            src, len(rows) + 1, "<rows>", len(rows), "too few data rows, at least 3 required"
        )
    data = np.asarray(rows, dtype=float)
    rownum = np.asarray(linenos)  # line numbers in the file (blank lines are skipped)
    t, v, tq, br, acc = (data[:, i] for i in range(5))
    dt = np.diff(t)
    bad = np.flatnonzero(dt <= 0)
    if bad.size:
        i = bad[0] + 1
        raise _err(
            src,
            rownum[i],
            "time_s",
            t[i],
            f"time not strictly increasing (previous {float(t[i - 1])!r})",
        )
    bad = np.flatnonzero(v < 0)
    if bad.size:
        raise _err(src, rownum[bad[0]], "speed_mps", v[bad[0]], "speed must be >= 0 m/s")
    bad = np.flatnonzero(np.abs(tq - np.round(tq)) > 1e-9)
    if bad.size:
        raise _err(
            src, rownum[bad[0]], "motor_torque_nm", tq[bad[0]], "torque must be an integer N m"
        )
    bad = np.flatnonzero((br != 0) & (br != 1))
    if bad.size:
        raise _err(src, rownum[bad[0]], "brake", br[bad[0]], "brake must be 0 or 1")
    mass = None
    if has_mass:
        m = data[:, 5]
        bad = np.flatnonzero(m != m[0])
        if bad.size:
            raise _err(
                src,
                rownum[bad[0]],
                MASS_COLUMN,
                m[bad[0]],
                f"mass_kg must be constant per log (first {float(m[0])!r})",
            )
        lo, hi = MASS_RANGE_KG
        if not lo <= m[0] <= hi:
            raise _err(
                src,
                rownum[0],
                MASS_COLUMN,
                m[0],
                f"mass_kg outside the allowed range [{lo}, {hi}] kg",
            )
        mass = float(m[0])
    return Log(t, v, tq, br.astype(np.int8), acc, mass, src)


def write_log(log: Log, path: str | os.PathLike, *, with_mass: bool | None = None) -> Path:
    """Write a log as CSV atomically (tmp file + ``os.replace``).

    Args:
        log: the log.
        path: destination.
        with_mass: write the ``mass_kg`` column (default: when ``log.mass_kg`` is set).
    """
    p = Path(path)
    with_mass = (log.mass_kg is not None) if with_mass is None else with_mass
    if with_mass and log.mass_kg is None:
        raise ValueError(f"{p}: with_mass=True but the log has no mass_kg label")
    cols = [log.time_s, log.speed_mps, log.motor_torque_nm, log.brake, log.accel_mps2]
    fmts = ["%.3f", "%.4f", "%d", "%d", "%.4f"]
    header = list(HEADER)
    if with_mass:
        cols.append(np.full(len(log), log.mass_kg))
        fmts.append("%.1f")
        header.append(MASS_COLUMN)
    arr = np.column_stack([np.asarray(c, dtype=float) for c in cols])
    with atomic_open(p) as fh:
        np.savetxt(fh, arr, fmt=fmts, delimiter=",", header=",".join(header), comments="")
    return p


def moving_average_runs(x: np.ndarray, run_id: np.ndarray, width: int) -> np.ndarray:
    """Centred moving average of ``x`` (n,) or (n, k) within runs of equal ``run_id``.

    The window shrinks symmetrically at run edges so it never spans two runs.
    """
    x = np.asarray(x, dtype=float)
    if width <= 1 or x.shape[0] == 0:
        return x.copy()
    squeeze = x.ndim == 1
    xs = x[:, None] if squeeze else x
    out = np.empty_like(xs)
    n = xs.shape[0]
    starts = np.flatnonzero(np.r_[True, run_id[1:] != run_id[:-1]])
    ends = np.r_[starts[1:], n]
    h = width // 2
    for s, e in zip(starts, ends, strict=True):
        seg = xs[s:e]
        c = np.vstack([np.zeros((1, seg.shape[1])), np.cumsum(seg, axis=0)])
        idx = np.arange(e - s)
        hw = np.minimum(h, np.minimum(idx, e - s - 1 - idx))
        out[s:e] = (c[idx + hw + 1] - c[idx - hw]) / (2 * hw + 1)[:, None]
    return out[:, 0] if squeeze else out


@dataclass
class Prepared:
    """A preprocessed log: valid samples only, with the Eq. 14 regression rows.

    With ``phi = a_sensor + g f(v)`` and ``y = F_t(T) - F_aero(v) - J_eq dv/dt`` (nominal spec),
    Eq. 14/15 read ``y = m (phi - bias + g f (scale - 1)) + ...``; the linear model used is
    ``y = X theta`` with ``X = [phi*tr, tr, phi*rg, rg]`` (``tr``/``rg``: traction /
    regeneration indicators), i.e. a slope and an offset for each torque sign.

    Attributes (arrays of shape (k,), k valid samples, in time order):
        time_s, speed_mps, torque_nm, accel_mps2, dvdt_mps2: raw signals at the valid samples.
        phi_mps2, y_n: per-sample regressor and target (unsmoothed).
        x_s, y_s: smoothed design matrix (k, 4) and target (k,), smoothed per valid run.
        run_id: id of the contiguous valid run each sample belongs to.
        segment_id: id of the stop-to-stop segment (split at standstills and gaps).
        segment_driving_s: (max segment id + 1,) seconds of driving (moving samples, braking
            included) of every segment id, indexed by id (0 where a segment has none).
        sample_period_s: the log's nominal sample period.
        removed: samples removed per rule.
        n_total: samples in the log.
        mass_timeline_kg: true mass at the valid samples (simulated logs) or None.
        source: the log's file name.
        label_kg: the log's label (``mass_kg`` or time-weighted true mean), or None.
    """

    time_s: np.ndarray
    speed_mps: np.ndarray
    torque_nm: np.ndarray
    accel_mps2: np.ndarray
    dvdt_mps2: np.ndarray
    phi_mps2: np.ndarray
    y_n: np.ndarray
    x_s: np.ndarray
    y_s: np.ndarray
    run_id: np.ndarray
    segment_id: np.ndarray
    sample_period_s: float
    removed: dict[str, int] = field(default_factory=dict)
    n_total: int = 0
    mass_timeline_kg: np.ndarray | None = None
    source: str = "<memory>"
    label_kg: float | None = None
    segment_driving_s: np.ndarray | None = None

    @property
    def valid_s(self) -> float:
        """Seconds of valid driving (valid samples times the sample period)."""
        return float(self.time_s.shape[0] * self.sample_period_s)

    @property
    def traction(self) -> np.ndarray:
        """Boolean (k,): logged torque >= 0."""
        return self.torque_nm >= 0


def sample_period_s(time_s: np.ndarray) -> float:
    """Nominal sample period: the median time step in s."""
    return float(np.median(np.diff(time_s)))


def preprocess(
    log: Log,
    spec: BusSpec = NOMINAL,
    *,
    min_speed_mps: float = 1.0,
    smooth_s: float = 1.0,
    min_valid_s: float = MIN_VALID_DRIVING_S,
) -> Prepared:
    """Apply the documented removal rules and build the Eq. 14 regression rows.

    Args:
        log: a validated log.
        spec: nominal constants used for F_t, F_aero, f(v), J_eq.
        min_speed_mps: ``standstill`` threshold in m/s.
        smooth_s: width of the moving-average smoother in s, at least 3 samples (applied
            identically to the target and the regressors, so the linear relation is
            preserved; it reduces the accelerometer noise in the regressor, which would
            otherwise bias the slope low).
        min_valid_s: least valid driving time in s; less raises ``ValueError``.

    Raises:
        ValueError: when fewer than ``min_valid_s`` seconds of valid driving remain
            (names the file, the rule and the removal counts).
    """
    n = len(log)
    t = np.asarray(log.time_s, float)
    v = np.asarray(log.speed_mps, float)
    tq = np.asarray(log.motor_torque_nm, float)
    br = np.asarray(log.brake).astype(bool)
    acc = np.asarray(log.accel_mps2, float)
    period = sample_period_s(t)
    gap_after = np.diff(t) > 1.5 * period
    block = np.r_[0, np.cumsum(gap_after)]
    # dv/dt by central differences inside each gap-free block
    dvdt = np.zeros(n)
    first = np.r_[True, block[1:] != block[:-1]]
    last = np.r_[block[1:] != block[:-1], True]
    inner = ~(first | last)
    idx = np.flatnonzero(inner)
    dvdt[idx] = (v[idx + 1] - v[idx - 1]) / (t[idx + 1] - t[idx - 1])
    standstill = v < min_speed_mps
    braking = br & ~standstill
    gap_edge = ~inner & ~standstill & ~braking
    valid = ~(standstill | braking | gap_edge)
    width = max(3, int(round(smooth_s / period)))
    if width % 2 == 0:
        width += 1
    # runs of consecutive valid samples inside a block
    brk = np.r_[True, (~valid[:-1]) | (block[1:] != block[:-1])]
    run_all = np.cumsum(brk)
    vi = np.flatnonzero(valid)
    run = run_all[vi]
    if vi.size:
        counts = np.bincount(run)
        short = counts[run] < max(3, width)
    else:
        short = np.zeros(0, bool)
    removed = {
        "standstill": int(standstill.sum()),
        "braking": int(braking.sum()),
        "gap": int(gap_edge.sum()),
        "short_run": int(short.sum()),
    }
    vi = vi[~short]
    run = run[~short]
    # stop-to-stop segments: a new segment after every standstill sample or gap
    seg_brk = np.r_[True, standstill[:-1] | (block[1:] != block[:-1])]
    seg_all = np.cumsum(seg_brk)
    segment = seg_all[vi]
    driving_s = np.bincount(seg_all[~standstill], minlength=int(seg_all[-1]) + 1) * period
    valid_s = vi.size * period
    if valid_s < min_valid_s:
        raise ValueError(
            f"{log.source}: row -, column speed_mps/brake, value {valid_s:.1f} s of valid driving: "
            f"rule min_valid_driving requires at least {min_valid_s:.0f} s moving (>= "
            f"{min_speed_mps} m/s) with brake=0 outside gaps (removed: {removed}, of {n} rows)"
        )
    g = spec.gravity_mps2
    vv, tt, aa, dd = v[vi], tq[vi], acc[vi], dvdt[vi]
    phi = aa + g * rolling_coefficient(vv, spec)
    y = tractive_force_n(tt, spec) - aero_force_n(vv, spec) - spec.rotational_mass_kg * dd
    tr = (tt >= 0).astype(float)
    rg = 1.0 - tr
    x = np.column_stack([phi * tr, tr, phi * rg, rg])
    x_s = moving_average_runs(x, run, width)
    y_s = moving_average_runs(y, run, width)
    mt = None if log.mass_timeline_kg is None else np.asarray(log.mass_timeline_kg, float)[vi]
    return Prepared(
        time_s=t[vi],
        speed_mps=vv,
        torque_nm=tt,
        accel_mps2=aa,
        dvdt_mps2=dd,
        phi_mps2=phi,
        y_n=y,
        x_s=x_s,
        y_s=y_s,
        run_id=run,
        segment_id=segment,
        sample_period_s=period,
        removed=removed,
        n_total=n,
        mass_timeline_kg=mt,
        source=log.source,
        label_kg=log.true_mean_mass_kg(),
        segment_driving_s=driving_s.astype(float),
    )


def crop(log: Log, start: int, stop: int) -> Log:
    """Rows ``start:stop`` of a log as a new log (time shifted to start at 0)."""
    sl = slice(start, stop)
    mt = None if log.mass_timeline_kg is None else log.mass_timeline_kg[sl]
    return Log(
        log.time_s[sl] - log.time_s[start],
        log.speed_mps[sl],
        log.motor_torque_nm[sl],
        log.brake[sl],
        log.accel_mps2[sl],
        log.mass_kg,
        f"{log.source}[{start}:{stop}]",
        mt,
        log.meta,
    )
