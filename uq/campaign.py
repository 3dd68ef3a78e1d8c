"""Chunked sampling campaigns on Dask (or serially), written atomically and resumable.

A campaign evaluates ``fn(inputs_chunk (m, d)) -> {name: array (m, ...)}`` over the rows of
an input array ``(n, d)`` in chunks of ``chunk_size`` rows. Each chunk's result is written
atomically to ``out_dir/chunk_000123.npz`` (with the sample indices under ``"__index__"``)
and ``out_dir/manifest.json`` records the seed, the chunking and SHA-256 hashes of the inputs
and of the user settings. A campaign in a directory whose manifest differs is refused;
``resume=True`` skips the chunks already on disk. Inputs are generated once from the seed
(:func:`campaign_inputs`), so they do not depend on the chunking or the worker, and the serial
path gives the same bits as Dask.

Execution: serial (default), a ``distributed.LocalCluster(n_workers=workers)`` on loopback,
an existing scheduler ``scheduler="tcp://host:port"``, or a given ``client``. A worker that
dies mid-chunk loses nothing: the scheduler reruns its task elsewhere and the partial
temporary file is never renamed into place.

Example:
    >>> import tempfile
    >>> import numpy as np
    >>> from busuq.uq import Normal, campaign_inputs, run_campaign
    >>> x = campaign_inputs([Normal(0.0, 1.0)], 10, seed=1)
    >>> res = run_campaign(lambda c: {"y": 2.0 * c[:, 0]}, x, tempfile.mkdtemp(),
    ...                    chunk_size=4, seed=1)
    >>> res.n_chunks, res.computed, bool(np.array_equal(res.outputs["y"], 2.0 * x[:, 0]))
    (3, [0, 1, 2], True)
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import math
import os
import re
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from busuq.uq.sampling import sample_inputs
from busuq.utils.atomic import atomic_open, write_json
from busuq.utils.textio import read_json
from busuq.utils.validation import check_count

__all__ = [
    "CampaignResult",
    "campaign_inputs",
    "check_dask",
    "dask_client",
    "sample_seeds",
    "run_campaign",
    "load_campaign",
]

MANIFEST = "manifest.json"
FORMAT = "busuq.campaign"
INDEX_KEY = "__index__"
_CHUNK_RE = re.compile(r"^chunk_(\d{6})\.npz$")
#: manifest keys that must agree before a directory is reused.
_COMPARED = ("n_samples", "n_inputs", "chunk_size", "seed", "inputs_sha256", "settings_sha256")


def campaign_inputs(dists: Any, n: int, seed: int, method: str = "random") -> np.ndarray:
    """The ``(n, d)`` inputs of a campaign, a pure function of (dists, n, seed, method)."""
    return sample_inputs(dists, n, method, np.random.default_rng(seed))


def sample_seeds(seed: int, n: int) -> np.ndarray:
    """One independent 64-bit seed per sample, ``(n,)`` uint64, independent of chunking.

    Put them in an input column (or look them up by sample index) when ``fn`` itself is
    random, e.g. one random road per sample.
    """
    ss = np.random.SeedSequence(seed)
    return ss.generate_state(n, dtype=np.uint64)


def _sha256_array(a: np.ndarray) -> str:
    h = hashlib.sha256()
    h.update(str((a.dtype.str, a.shape)).encode())
    h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def _sha256_json(obj: Any) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, allow_nan=False).encode()).hexdigest()


def _chunk_path(out_dir: Path, i: int) -> Path:
    return out_dir / f"chunk_{i:06d}.npz"


def _write_npz_atomic(path: Path, arrays: dict[str, np.ndarray]) -> None:
    with atomic_open(path, "wb", fsync=True) as f:
        np.savez(f, **arrays)


def _run_chunk(fn: Callable, x: np.ndarray, start: int, path: str) -> tuple[int, str]:
    """Evaluate one chunk and write it; runs on a worker (or serially)."""
    out = fn(x)
    if not isinstance(out, dict) or not out:
        raise ValueError(f"campaign fn returned {type(out).__name__}; expected a non-empty dict "
                         "of arrays")
    arrays: dict[str, np.ndarray] = {}
    for k, v in out.items():
        a = np.asarray(v)
        if k == INDEX_KEY or not isinstance(k, str) or not k.isidentifier():
            raise ValueError(f"campaign fn returned an invalid key {k!r}")
        if a.ndim == 0 or a.shape[0] != x.shape[0]:
            raise ValueError(f"campaign fn output {k!r} has shape {a.shape}; expected "
                             f"({x.shape[0]}, ...)")
        arrays[k] = a
    arrays[INDEX_KEY] = np.arange(start, start + x.shape[0], dtype=np.int64)
    _write_npz_atomic(Path(path), arrays)
    return start, path


def _chunk_ok(path: Path, start: int, m: int) -> bool:
    try:
        with np.load(path) as z:
            idx = z[INDEX_KEY]
    except Exception:  # noqa: BLE001 - unreadable counts as missing
        return False
    return idx.shape == (m,) and bool(np.array_equal(idx, np.arange(start, start + m)))


@dataclass
class CampaignResult:
    """Outcome of :func:`run_campaign`.

    Attributes:
        out_dir: the output directory.
        n_chunks: number of chunks.
        computed: chunk ids evaluated in this call.
        skipped: chunk ids found on disk (``resume=True``).
        outputs: ``{name: array (n, ...)}`` in sample order.
        manifest: the manifest written.
    """

    out_dir: Path
    n_chunks: int
    computed: list[int]
    skipped: list[int]
    outputs: dict[str, np.ndarray] = field(repr=False)
    manifest: dict[str, Any] = field(repr=False)


def _prepare_dir(out_dir: Path, manifest: dict[str, Any], resume: bool) -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    mpath = out_dir / MANIFEST
    chunks = [p for p in out_dir.iterdir() if _CHUNK_RE.match(p.name)]
    if mpath.exists():
        try:
            old = read_json(mpath)  # not UTF-8 / not JSON: names the file, line and byte
        except ValueError as exc:
            raise ValueError(f"{exc}; use another out_dir") from None
        diff = [k for k in _COMPARED if old.get(k) != manifest[k]]
        if old.get("format") != FORMAT or diff:
            detail = ", ".join(f"{k}: {old.get(k)!r} on disk vs {manifest[k]!r}" for k in diff)
            raise ValueError(f"out_dir={out_dir} holds a campaign with different settings "
                             f"({detail or 'format'}); use another directory")
        if not resume:
            raise ValueError(f"out_dir={out_dir} already holds this campaign "
                             f"({len(chunks)} chunks); pass resume=True to continue it")
    elif chunks:
        raise ValueError(f"out_dir={out_dir} holds chunk files but no {MANIFEST}; refusing "
                         "to mix results")
    for p in out_dir.iterdir():  # temporary files of interrupted writes
        if p.name.startswith(".chunk_") and p.name.endswith(".tmp"):
            p.unlink(missing_ok=True)
    write_json(mpath, manifest)


def run_campaign(
    fn: Callable[[np.ndarray], dict[str, Any]],
    inputs: Any,
    out_dir: str | os.PathLike,
    *,
    chunk_size: int,
    seed: int | None = None,
    settings: dict[str, Any] | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    client: Any = None,
    resume: bool = False,
    progress: bool = False,
    retries: int = 3,
) -> CampaignResult:
    """Evaluate ``fn`` over ``inputs`` in chunks, serially or on Dask, resumably.

    Args:
        fn: ``(m, d) -> {name: array (m, ...)}``; must be picklable for Dask (a module-level
            function or a ``functools.partial`` of one) and deterministic given its inputs.
        inputs: ``(n, d)`` array (e.g. from :func:`campaign_inputs`).
        out_dir: output directory (created).
        chunk_size: rows per chunk (>= 1).
        seed: the seed the inputs came from (recorded and compared; optional).
        settings: JSON-serialisable settings of ``fn`` (recorded, hashed and compared).
        workers: run on a new loopback ``LocalCluster`` with this many worker processes.
        scheduler: address ``tcp://host:port`` of an existing Dask scheduler.
        client: an existing ``distributed.Client`` (overrides workers/scheduler).
        resume: continue a campaign in ``out_dir``, skipping chunks on disk.
        progress: show a tqdm progress bar.
        retries: Dask retries of a chunk that raised.

    Returns:
        A :class:`CampaignResult` with the concatenated outputs.

    Raises:
        ValueError: bad arguments, or ``out_dir`` holds a different or unfinished campaign
            and ``resume`` is not set.
    """
    x = np.asarray(inputs, dtype=float)
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2 or x.shape[0] < 1:
        raise ValueError(f"inputs has shape {x.shape}; expected (n, d) with n >= 1")
    chunk_size = check_count("chunk_size", chunk_size, lo=1)
    workers = check_dask(workers, scheduler)
    settings = {} if settings is None else settings
    n, d = x.shape
    n_chunks = math.ceil(n / chunk_size)
    manifest = {
        "format": FORMAT, "version": 1, "n_samples": n, "n_inputs": d,
        "chunk_size": int(chunk_size), "n_chunks": n_chunks,
        "seed": None if seed is None else int(seed),
        "inputs_sha256": _sha256_array(x), "settings": settings,
        "settings_sha256": _sha256_json(settings),
        "fn": f"{getattr(fn, '__module__', '?')}.{getattr(fn, '__qualname__', repr(fn))}",
    }
    out = Path(out_dir)
    _prepare_dir(out, manifest, resume)
    starts = [i * chunk_size for i in range(n_chunks)]
    sizes = [min(chunk_size, n - s) for s in starts]
    todo, skipped = [], []
    for i, (s, m) in enumerate(zip(starts, sizes, strict=True)):
        (skipped if resume and _chunk_ok(_chunk_path(out, i), s, m) else todo).append(i)

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n_chunks, initial=len(skipped), unit="chunk", desc="campaign")
    try:
        if client is None and workers is None and scheduler is None:
            for i in todo:
                s = starts[i]
                _run_chunk(fn, x[s:s + sizes[i]], s, str(_chunk_path(out, i)))
                if bar is not None:
                    bar.update(1)
        else:
            _run_dask(fn, x, starts, sizes, todo, out, client, workers, scheduler, bar, retries)
    finally:
        if bar is not None:
            bar.close()
    outputs = load_campaign(out)
    return CampaignResult(out, n_chunks, todo, skipped, outputs, manifest)


def check_dask(workers: int | None, scheduler: str | None) -> int | None:
    """Validate the Dask options of :func:`dask_client` (before any work); returns
    ``workers``.

    Raises:
        ValueError: ``workers`` outside 1-256, or ``scheduler`` not an address like
            ``tcp://host:port``.
    """
    if workers is not None:
        workers = check_count("workers", workers, 1, 256)
    if scheduler is not None and not str(scheduler).startswith(("tcp://", "inproc://")):
        raise ValueError(f"scheduler={scheduler!r} is not an address like tcp://host:port")
    return workers


@contextlib.contextmanager
def dask_client(workers: int | None = None, scheduler: str | None = None,
                client: Any = None) -> Iterator[Any]:
    """A ``distributed.Client`` for the block: ``client`` as given, else one connected to
    ``scheduler``, else a new loopback ``LocalCluster`` of ``workers`` processes with one
    thread each (no dashboard, errors only in its logs). What it opened it closes.
    """
    from distributed import Client, LocalCluster

    workers = check_dask(workers, scheduler)
    if client is not None:
        yield client
        return
    cluster = None
    if scheduler is not None:
        own = Client(scheduler)
    else:
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               host="127.0.0.1", dashboard_address=None,
                               silence_logs=logging.ERROR)
        own = Client(cluster)
    try:
        yield own
    finally:
        own.close()
        if cluster is not None:
            cluster.close()


def _run_dask(fn, x, starts, sizes, todo, out, client, workers, scheduler, bar, retries):
    from distributed import as_completed

    with dask_client(workers, scheduler, client) as c:
        token = uuid.uuid4().hex[:8]  # task keys only; never affects the numbers
        futures = [
            c.submit(_run_chunk, fn, x[starts[i]:starts[i] + sizes[i]], starts[i],
                     str(_chunk_path(out, i)), key=f"busuq-chunk-{token}-{i:06d}",
                     pure=False, retries=retries)
            for i in todo
        ]
        for fut in as_completed(futures):
            fut.result()  # re-raises a chunk's error here
            if bar is not None:
                bar.update(1)


def load_campaign(out_dir: str | os.PathLike) -> dict[str, np.ndarray]:
    """Load and concatenate every chunk of a finished campaign in sample order.

    Raises:
        ValueError: missing manifest, missing or duplicated samples, mismatched keys.
        FileNotFoundError: ``out_dir`` does not exist.
    """
    out = Path(out_dir)
    if not out.is_dir():
        raise FileNotFoundError(f"campaign directory not found: {out}")
    mpath = out / MANIFEST
    if not mpath.exists():
        raise ValueError(f"{out}: no {MANIFEST}; not a campaign directory")
    manifest = read_json(mpath)
    n, n_chunks = int(manifest["n_samples"]), int(manifest["n_chunks"])
    parts: list[dict[str, np.ndarray]] = []
    missing = []
    for i in range(n_chunks):
        p = _chunk_path(out, i)
        if not p.exists():
            missing.append(i)
            continue
        with np.load(p) as z:
            parts.append({k: z[k] for k in z.files})
    if missing:
        raise ValueError(f"{out}: {len(missing)} of {n_chunks} chunks missing (first "
                         f"{missing[:5]}); run again with resume=True")
    idx = np.concatenate([p[INDEX_KEY] for p in parts])
    if idx.shape != (n,) or not np.array_equal(idx, np.arange(n)):
        raise ValueError(f"{out}: sample indices are not exactly 0..{n - 1} (lost or "
                         "duplicated samples)")
    keys = [k for k in parts[0] if k != INDEX_KEY]
    if any(sorted(k for k in p if k != INDEX_KEY) != sorted(keys) for p in parts):
        raise ValueError(f"{out}: chunks have different output keys")
    return {k: np.concatenate([p[k] for p in parts]) for k in keys}

