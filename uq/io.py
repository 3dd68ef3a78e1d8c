"""Read, write and fit distributions: the ``busuq.distribution`` JSON format (version 1).

File format::

    {"format": "busuq.distribution", "version": 1, "name": str|null,
     "kind": "normal|skewnorm|truncated|kde|bounded_kde|histogram|empirical|point|mixture|
              scipy", "unit": "kg",
     "params": {...kind specific...}, "samples": [...] (kde/bounded_kde/empirical only),
     "support": [lo, hi]|null, "summary": {"mean": .., "std": .., "skewness": ..},
     "provenance": "free text", "goodness_of_fit": {...}|absent,
     "alternatives": {"<label>": {<same object without alternatives>}}|absent,
     "extra": {...}|absent}

Infinite bounds are written as ``null`` (JSON has no infinity).

Example:
    >>> import tempfile, pathlib
    >>> from busuq.uq import Normal, save_distribution, load_distribution
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "d.json"
    >>> _ = save_distribution(Normal(1.0, 2.0, name="demo"), p)
    >>> load_distribution(p).std()
    2.0
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from busuq.uq.distributions import (
    KDE,
    BoundedKDE,
    Distribution,
    Empirical,
    FromScipy,
    Histogram,
    Mixture,
    Normal,
    PointMass,
    SkewNormal,
    Truncated,
    _samples_1d,
)
from busuq.utils.atomic import write_json
from busuq.utils.textio import read_text

__all__ = [
    "BUILTIN_NAMES",
    "from_dict",
    "load_distribution",
    "save_distribution",
    "fit_distribution",
    "goodness_of_fit",
]

FORMAT = "busuq.distribution"
VERSION = 1
KINDS = ("normal", "skewnorm", "truncated", "kde", "bounded_kde", "histogram", "empirical",
         "point", "mixture", "scipy")
#: Named distributions shipped in ``assets/distributions``.
BUILTIN_NAMES = ("real", "ass1", "ass2")
FIT_KINDS = ("normal", "skewnorm", "kde", "histogram", "empirical")


def _num(obj: dict, key: str, where: str, allow_none: bool = False) -> float:
    if key not in obj:
        raise ValueError(f"{where}: missing key '{key}'")
    v = obj[key]
    if v is None and allow_none:
        return math.nan
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ValueError(f"{where}: key '{key}'={v!r} is not a number")
    return float(v)


def from_dict(obj: dict[str, Any], where: str = "distribution") -> Distribution:
    """Build a distribution from its JSON object (``alternatives`` are ignored).

    Args:
        obj: the decoded JSON object.
        where: label for error messages (usually the file name).

    Raises:
        ValueError: unknown format/version/kind or missing/invalid params (names ``where``
            and the key).
    """
    if not isinstance(obj, dict):
        raise ValueError(f"{where}: expected a JSON object, got {type(obj).__name__}")
    if obj.get("format") != FORMAT:
        raise ValueError(f"{where}: key 'format'={obj.get('format')!r}, expected {FORMAT!r}")
    if obj.get("version") != VERSION:
        raise ValueError(f"{where}: key 'version'={obj.get('version')!r}, expected {VERSION}")
    kind = obj.get("kind")
    if kind not in KINDS:
        raise ValueError(f"{where}: key 'kind'={kind!r} is not one of {KINDS}")
    params = obj.get("params")
    if not isinstance(params, dict):
        raise ValueError(f"{where}: key 'params' is missing or not an object")
    meta = {
        "name": obj.get("name"),
        "unit": obj.get("unit", "kg"),
        "provenance": obj.get("provenance", ""),
    }
    w = f"{where}: params"
    try:
        if kind == "normal":
            return Normal(_num(params, "mean", w), _num(params, "std", w), **meta)
        if kind == "skewnorm":
            return SkewNormal(_num(params, "loc", w), _num(params, "scale", w),
                              _num(params, "shape", w), **meta)
        if kind == "truncated":
            if "base" not in params:
                raise ValueError(f"{w}: missing key 'base'")
            base = from_dict(params["base"], f"{where}: params.base")
            lo = _num(params, "lower", w, allow_none=True)
            hi = _num(params, "upper", w, allow_none=True)
            return Truncated(base, -math.inf if math.isnan(lo) else lo,
                             math.inf if math.isnan(hi) else hi, **meta)
        if kind in ("kde", "empirical"):
            if "samples" not in obj or not isinstance(obj["samples"], list):
                raise ValueError(f"{where}: key 'samples' is missing or not a list")
            samples = _samples_1d(obj["samples"], f"{where}: samples", min_n=1)
            if kind == "empirical":
                return Empirical(samples, **meta)
            kde = KDE(samples, bandwidth=_num(params, "bandwidth", w), **meta)
            rule = params.get("bandwidth_rule", "fixed")
            kde.bandwidth_rule = rule if rule in ("scott", "silverman", "fixed") else "fixed"
            return kde
        if kind == "bounded_kde":
            if "samples" not in obj or not isinstance(obj["samples"], list):
                raise ValueError(f"{where}: key 'samples' is missing or not a list")
            weights = params.get("weights")
            if weights is not None and not isinstance(weights, list):
                raise ValueError(f"{w}: key 'weights' is not a list")
            return BoundedKDE(obj["samples"], _num(params, "bandwidth", w),
                              _num(params, "lower", w), _num(params, "upper", w),
                              weights=weights, **meta)
        if kind == "point":
            return PointMass(_num(params, "value", w), **meta)
        if kind == "mixture":
            comps, weights = params.get("components"), params.get("weights")
            if not isinstance(comps, list) or not comps:
                raise ValueError(f"{w}: key 'components' is missing or not a non-empty list")
            if not isinstance(weights, list):
                raise ValueError(f"{w}: key 'weights' is missing or not a list")
            return Mixture([from_dict(c, f"{where}: params.components[{i}]")
                            for i, c in enumerate(comps)], weights, **meta)
        if kind == "histogram":
            for k in ("edges", "counts"):
                if not isinstance(params.get(k), list):
                    raise ValueError(f"{w}: key '{k}' is missing or not a list")
            return Histogram(params["edges"], params["counts"], **meta)
        # scipy
        name = params.get("name")
        dist = getattr(stats, name, None) if isinstance(name, str) else None
        if not isinstance(dist, stats.rv_continuous):
            raise ValueError(f"{w}: key 'name'={name!r} is not a continuous scipy.stats name")
        args = params.get("args", [])
        kwds = params.get("kwds", {})
        if not isinstance(args, list) or not isinstance(kwds, dict):
            raise ValueError(f"{w}: keys 'args' (list) / 'kwds' (object) are invalid")
        return FromScipy(dist(*args, **kwds), **meta)
    except ValueError as exc:
        msg = str(exc)
        raise ValueError(msg if msg.startswith(where) else f"{where}: {msg}") from None


def _read(path: Path) -> dict[str, Any]:
    try:
        text = read_text(path, line_word="line")  # not UTF-8: names file, line and byte
    except FileNotFoundError:
        raise FileNotFoundError(f"distribution file not found: {path}") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON ({exc})") from None


def _resolve(name_or_path: str | os.PathLike) -> Path:
    s = str(name_or_path)
    if isinstance(name_or_path, os.PathLike) or s.endswith(".json") or os.sep in s or "/" in s:
        return Path(name_or_path)
    from busuq import assets

    try:
        return assets.path("distributions", s + ".json")
    except FileNotFoundError:
        raise ValueError(
            f"distribution name {s!r} is unknown; built-in names are {list(BUILTIN_NAMES)} "
            "(or give a path to a .json file)"
        ) from None


def load_distribution(name_or_path: str | os.PathLike, kind: str | None = None) -> Distribution:
    """Load a built-in named distribution (``"real"``, ``"ass1"``, ``"ass2"``) or a JSON file.

    Args:
        name_or_path: a built-in name or a path to a ``busuq.distribution`` JSON file.
        kind: label of one of the file's ``alternatives`` to load instead of the main
            distribution (``None``: the main one; the main's own kind also selects it).

    Raises:
        ValueError: unknown name, invalid file, unknown alternative.
        FileNotFoundError: a path that does not exist.
    """
    path = _resolve(name_or_path)
    obj = _read(path)
    if kind is None:
        return from_dict(obj, str(path))
    alts = obj.get("alternatives") or {}
    if not isinstance(alts, dict):
        raise ValueError(f"{path}: key 'alternatives' is not an object")
    if kind in alts:
        return from_dict(alts[kind], f"{path}: alternatives.{kind}")
    if obj.get("kind") == kind:
        return from_dict(obj, str(path))
    raise ValueError(
        f"{path}: kind={kind!r} is neither the main kind {obj.get('kind')!r} nor one of the "
        f"alternatives {sorted(alts)}"
    )


def save_distribution(
    dist: Distribution,
    path: str | os.PathLike,
    *,
    alternatives: dict[str, Distribution] | None = None,
    extra: dict[str, Any] | None = None,
    goodness_of_fit: dict[str, Any] | None = None,
) -> Path:
    """Write ``dist`` (plus optional alternatives and extra data) as JSON, atomically.

    Args:
        dist: the main distribution.
        path: output file.
        alternatives: label -> distribution, stored under ``"alternatives"``.
        extra: any JSON-serialisable data, stored under ``"extra"``.
        goodness_of_fit: stored under ``"goodness_of_fit"`` (see :func:`goodness_of_fit`).

    Returns:
        The path written.
    """
    if not isinstance(dist, Distribution):
        raise ValueError(f"dist={dist!r} is not a busuq.uq Distribution")
    obj = dist.to_dict()
    if goodness_of_fit is not None:
        obj["goodness_of_fit"] = goodness_of_fit
    if alternatives:
        obj["alternatives"] = {}
        for label, alt in alternatives.items():
            if not isinstance(alt, Distribution):
                raise ValueError(f"alternatives[{label!r}] is not a busuq.uq Distribution")
            obj["alternatives"][str(label)] = alt.to_dict()
    if extra is not None:
        obj["extra"] = extra
    return write_json(path, obj)


def fit_distribution(
    samples: Any,
    kind: str,
    *,
    bins: int | str = "auto",
    name: str | None = None,
    unit: str = "kg",
    provenance: str = "",
) -> Distribution:
    """Fit a distribution to 1-D samples.

    - ``"normal"``: sample mean and std (ddof = 1).
    - ``"skewnorm"``: maximum likelihood (``scipy.stats.skewnorm.fit``), started from the
      method-of-moments solution; falls back to the normal when the data are symmetric.
    - ``"kde"``: Gaussian KDE with Scott's bandwidth.
    - ``"histogram"``: ``numpy.histogram(samples, bins)``.
    - ``"empirical"``: the samples themselves.

    Args:
        samples: data, shape ``(n,)`` in ``unit``.
        kind: one of the kinds above.
        bins: histogram bins (numpy's ``bins`` argument).

    Raises:
        ValueError: unknown kind, too few or non-finite samples.
    """
    x = _samples_1d(samples, min_n=3)
    meta = {"name": name, "unit": unit, "provenance": provenance}
    if kind == "normal":
        return Normal(float(x.mean()), float(x.std(ddof=1)), **meta)
    if kind == "skewnorm":
        g = float(stats.skew(x))
        gmax = 0.99
        g0 = max(-gmax, min(gmax, g))
        start = SkewNormal.from_moments(float(x.mean()), float(x.std()), g0)
        a, loc, scale = stats.skewnorm.fit(x, start.shape, loc=start.loc, scale=start.scale)
        cand = SkewNormal(loc, scale, a, **meta)
        if float(np.sum(cand.logpdf(x))) < float(np.sum(start.logpdf(x))):
            cand = SkewNormal(start.loc, start.scale, start.shape, **meta)
        return cand
    if kind == "kde":
        return KDE(x, "scott", **meta)
    if kind == "histogram":
        counts, edges = np.histogram(x, bins=bins)
        return Histogram(edges, counts, **meta)
    if kind == "empirical":
        return Empirical(x, **meta)
    raise ValueError(f"kind={kind!r} is not one of {FIT_KINDS}")


def goodness_of_fit(dist: Distribution, samples: Any) -> dict[str, float]:
    """Goodness of fit of ``dist`` to ``samples``.

    Returns:
        ``{"n": n, "n_params": k, "ks_statistic", "ks_pvalue"`` (one-sample Kolmogorov-Smirnov
        against ``dist.cdf``), ``"log_likelihood"`` (sum of logpdf), ``"aic"`` = 2k - 2 lnL,
        ``"bic"`` = k ln n - 2 lnL``}``. For an :class:`Empirical` or a distribution with
        point masses (no density, or not only one) the three likelihood entries are ``None``.
    """
    x = _samples_1d(samples, min_n=1)
    ks = stats.kstest(x, lambda t: dist.cdf(t))
    k = int(dist.n_params)
    out: dict[str, Any] = {
        "n": int(x.size),
        "n_params": k,
        "ks_statistic": float(ks.statistic),
        "ks_pvalue": float(ks.pvalue),
    }
    if isinstance(dist, Empirical) or dist.atoms:
        out.update(log_likelihood=None, aic=None, bic=None)
        return out
    ll = float(np.sum(dist.logpdf(x)))
    out["log_likelihood"] = ll if math.isfinite(ll) else None
    out["aic"] = 2 * k - 2 * ll if math.isfinite(ll) else None
    out["bic"] = k * math.log(x.size) - 2 * ll if math.isfinite(ll) else None
    return out
