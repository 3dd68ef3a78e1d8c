"""Campaign engine: serial vs Dask bit identity, a worker killed mid-run, resume, refusal."""

from __future__ import annotations

import functools
import json
import os
import sys
import time

import cloudpickle
import numpy as np
import pytest

from busuq.uq import (
    Normal,
    SkewNormal,
    campaign_inputs,
    load_campaign,
    run_campaign,
    sample_seeds,
)

# Worker processes cannot import this test module: ship its functions by value.
cloudpickle.register_pickle_by_value(sys.modules[__name__])

DISTS = [SkewNormal(17424.4, 2444.2, -1.706), Normal(3000.0, 300.0)]


def model(x):
    """A deterministic, row-wise model with a time-series and a scalar output."""
    t = np.linspace(0.0, 1.0, 25)
    y = np.sin(2 * np.pi * t[None, :] * x[:, :1] / 15000.0) * x[:, 1:2]
    rng_rows = [np.random.default_rng(int(s)).normal() for s in x[:, 2]]
    return {"series": y, "noise": np.asarray(rng_rows), "sum": x[:, 0] + x[:, 1]}


def slow_model_killing_once(x, marker_dir):
    """Like ``model`` but the first attempt at the chunk holding sample 40 kills its worker."""
    time.sleep(0.05)
    if 40 in range(int(x[0, 3]), int(x[-1, 3]) + 1):
        try:
            fd = os.open(os.path.join(marker_dir, "killed"), os.O_CREAT | os.O_EXCL)
        except FileExistsError:
            pass
        else:
            os.close(fd)
            os._exit(1)  # the worker process dies mid-task
    return model(x)


def failing_after(x, limit):
    if x[0, 3] >= limit:
        raise RuntimeError("interrupted")
    return model(x)


def _inputs(n=100, seed=7):
    x = campaign_inputs(DISTS, n, seed)
    seeds = sample_seeds(seed, n).astype(float)  # exact up to 2^53: fine as a per-row seed
    return np.column_stack([x, seeds % 2**52, np.arange(n, dtype=float)])


def test_inputs_do_not_depend_on_chunking():
    a = campaign_inputs(DISTS, 100, 7)
    np.testing.assert_array_equal(a[:40], campaign_inputs(DISTS, 100, 7)[:40])
    np.testing.assert_array_equal(sample_seeds(3, 10), sample_seeds(3, 10))
    assert not np.array_equal(a, campaign_inputs(DISTS, 100, 8))


def test_serial_campaign_resume_and_refusal(tmp_path):
    x = _inputs()
    ref = model(x)
    with pytest.raises(RuntimeError, match="interrupted"):
        run_campaign(functools.partial(failing_after, limit=50), x, tmp_path / "c",
                     chunk_size=16, seed=7)
    done = sorted(p.name for p in (tmp_path / "c").glob("chunk_*.npz"))
    assert done == [f"chunk_{i:06d}.npz" for i in range(4)]  # rows 0..63 -> chunks 0..3 ok
    with pytest.raises(ValueError, match="resume=True"):
        run_campaign(model, x, tmp_path / "c", chunk_size=16, seed=7)
    res = run_campaign(model, x, tmp_path / "c", chunk_size=16, seed=7, resume=True)
    assert res.skipped == [0, 1, 2, 3] and res.computed == [4, 5, 6]
    for k, v in ref.items():
        np.testing.assert_array_equal(res.outputs[k], v)
    manifest = json.loads((tmp_path / "c" / "manifest.json").read_text())
    assert manifest["seed"] == 7 and manifest["chunk_size"] == 16 and manifest["n_chunks"] == 7
    for kw, key in (({"chunk_size": 10}, "chunk_size"), ({"seed": 8}, "seed"),
                    ({"settings": {"road": "sine"}}, "settings_sha256")):
        args = {"chunk_size": 16, "seed": 7, "resume": True, **kw}
        with pytest.raises(ValueError, match=key):
            run_campaign(model, x, tmp_path / "c", **args)
    with pytest.raises(ValueError, match="inputs_sha256"):
        run_campaign(model, x + 1.0, tmp_path / "c", chunk_size=16, seed=7, resume=True)
    (tmp_path / "c" / "chunk_000002.npz").unlink()
    with pytest.raises(ValueError, match="missing"):
        load_campaign(tmp_path / "c")
    # a damaged manifest is an error naming the file and the place
    mpath = tmp_path / "c" / "manifest.json"
    mpath.write_bytes(b'{"format": "busuq.campaign",\n "seed": \xff}')
    for call in (lambda: load_campaign(tmp_path / "c"),
                 lambda: run_campaign(model, x, tmp_path / "c", chunk_size=16, seed=7,
                                      resume=True)):
        with pytest.raises(ValueError, match=rf"{mpath}: line 2, byte 10: not UTF-8 text"):
            call()
    mpath.write_text('{"format": "busuq.campaign",\n "seed": }')
    with pytest.raises(ValueError, match=rf"{mpath}: line 2, column 10: not valid JSON"):
        load_campaign(tmp_path / "c")


def test_dask_two_workers_killed_worker_matches_serial(tmp_path):
    x = _inputs()
    serial = run_campaign(model, x, tmp_path / "serial", chunk_size=8, seed=7)
    marker = tmp_path / "marker"
    marker.mkdir()
    t0 = time.perf_counter()
    res = run_campaign(functools.partial(slow_model_killing_once, marker_dir=str(marker)), x,
                       tmp_path / "dask", chunk_size=8, seed=7, workers=2)
    elapsed = time.perf_counter() - t0
    assert (marker / "killed").exists()  # a worker really died mid-run
    assert res.computed == list(range(13)) and res.n_chunks == 13
    assert sorted(p.name for p in (tmp_path / "dask").iterdir()) == sorted(
        ["manifest.json"] + [f"chunk_{i:06d}.npz" for i in range(13)])  # no stray tmp files
    for k in serial.outputs:
        np.testing.assert_array_equal(res.outputs[k], serial.outputs[k])  # bit identical
    assert elapsed < 60.0


def test_existing_scheduler_address(tmp_path):
    from distributed import LocalCluster

    x = _inputs(40)
    serial = run_campaign(model, x, tmp_path / "s", chunk_size=7, seed=7)
    with LocalCluster(n_workers=2, processes=False, threads_per_worker=1, protocol="tcp://",
                      host="127.0.0.1",
                      dashboard_address=None) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        res = run_campaign(model, x, tmp_path / "d", chunk_size=7, seed=7,
                           scheduler=cluster.scheduler_address, progress=True)
    for k in serial.outputs:
        np.testing.assert_array_equal(res.outputs[k], serial.outputs[k])
    with pytest.raises(ValueError, match="scheduler="):
        run_campaign(model, x, tmp_path / "e", chunk_size=7, scheduler="localhost:1")
