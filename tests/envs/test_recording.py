"""Rerun recordings: write, read back with ``rerun.chunk.RrdReader``, compare with the model.

Every value check compares what the file holds against the simulation (or the env) that
produced it; the 3D geometry is checked against the model's own kinematics (a spring's
drawn length change equals the simulated deflection) and against scipy's rotations.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np
import pyarrow as pa
import pytest
import rerun as rr
from gymnasium import spaces
from rerun.chunk import RrdReader
from scipy.spatial.transform import Rotation

from busuq.envs import recording as R
from busuq.envs.mjcf import corner_geometry
from busuq.envs.model import BusModel
from busuq.envs.params import BusParams
from busuq.envs.roads import rear_delay_s, sine_road
from busuq.envs.simulate import simulate

PARAMS = BusParams()
XS, YS = corner_geometry(PARAMS)
R_W = PARAMS.front.tyre.rolling_radius_m
H_CG = PARAMS.body.cg_height_m
SPEED = 16.67
MASSES = np.array([9_000.0, 15_234.4, 27_500.0])


# --------------------------------------------------------------------------- reading helper
def read_rrd(path: Path) -> dict[str, dict]:
    """entity -> {"static": {column: last value}, "t_ns": (T,), "cols": {column: [rows]}}."""
    out: dict[str, dict] = {}
    for chunk in RrdReader(path).stream().to_chunks():
        rb = chunk.to_record_batch()
        e = out.setdefault(chunk.entity_path, {"static": {}, "t_ns": [], "cols": {}})
        names = [n for n in rb.schema.names if not n.startswith("rerun.")]
        if chunk.is_static:
            for n in names:
                e["static"][n] = rb.column(n).to_pylist()[-1]
            continue
        t = rb.column(R.TIMELINE).cast(pa.int64()).to_numpy()
        e["t_ns"].append(t)
        for n in names:
            if n != R.TIMELINE:
                e["cols"].setdefault(n, []).extend(rb.column(n).to_pylist())
    for e in out.values():
        t = np.concatenate(e["t_ns"]) if e["t_ns"] else np.zeros(0, np.int64)
        order = np.argsort(t, kind="stable")
        e["t_ns"] = t[order]
        e["cols"] = {n: [v[i] for i in order] for n, v in e["cols"].items()}
    return out


def values(e: dict, column: str = "Scalars:scalars") -> np.ndarray:
    """Rows of a list column as an array (T, width[, 3])."""
    return np.array(e["cols"][column], dtype=float)


def scalar(v):
    return v[0] if isinstance(v, list) else v


# --------------------------------------------------------------------------- unit helpers
def test_decimation_step():
    assert R.decimation_step(1e-3, 100.0) == 10
    assert R.decimation_step(1e-3, 200.0) == 5
    assert R.decimation_step(1e-3, None) == 1
    assert R.decimation_step(1e-3, 5000.0) == 1  # never below one step
    for bad in (0.0, -1.0, math.inf, math.nan):
        with pytest.raises(ValueError, match="display_rate_hz"):
            R.decimation_step(1e-3, bad)


def test_mass_colors_one_scale():
    m = np.linspace(6_000, 30_000, 7)
    c = R.mass_colors(m).astype(float)
    # viridis gets lighter monotonically: luminance increases with the mass
    lum = c @ np.array([0.2126, 0.7152, 0.0722])
    assert np.all(np.diff(lum) > 0)
    # the same scale for an explicit range: a subset of masses keeps its colours
    sub = R.mass_colors(m[2:4], (m[0], m[-1]))
    np.testing.assert_array_equal(sub, c[2:4].astype(np.uint8))
    # out-of-range masses are clipped to the ends
    np.testing.assert_array_equal(R.mass_colors([1.0, 1e9], (m[0], m[-1])), c[[0, -1]])
    with pytest.raises(ValueError, match="mass_range_kg"):
        R.mass_colors(m, (3.0, 1.0))


def test_body_rotation_is_the_mjcf_joint_chain():
    roll = np.array([0.0, 0.03, -0.2, 0.1])
    pitch = np.array([0.0, -0.05, 0.15, 0.1])
    quat, mat = R._body_rotation(roll, pitch)
    ref = Rotation.from_euler("XY", np.stack([roll, -pitch], axis=1))  # R_x(roll) R_y(-pitch)
    np.testing.assert_allclose(mat, ref.as_matrix(), atol=1e-12)
    np.testing.assert_allclose(Rotation.from_quat(quat).as_matrix(), ref.as_matrix(),
                               atol=1e-12)
    # positive pitch lifts the front, positive roll lifts the left side
    _, m = R._body_rotation(np.array([0.0, 0.01]), np.array([0.01, 0.0]))
    assert (m[0] @ [4.0, 0, 0])[2] > 0 and (m[1] @ [0, 1.0, 0])[2] > 0


# --------------------------------------------------------------------------- batch runs
@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    road = sine_road(0.05, 2.0, rear_delay_s=rear_delay_s(PARAMS.wheelbase_m, SPEED))
    res = simulate(MASSES, road, 0.805)
    path = tmp_path_factory.mktemp("rec") / "runs.rrd"
    out = R.record_runs(res, path, display_rate_hz=100.0)
    assert out == path
    return res, path, read_rrd(path)


def test_entity_paths_and_row_counts(recorded):
    res, path, data = recorded
    k = 10
    rows = len(range(0, res.time_s.size, k))
    assert rows == 81
    roots = [R.run_entity(i, m) for i, m in enumerate(MASSES)]
    assert roots == ["runs/0000_m9000kg", "runs/0001_m15234kg", "runs/0002_m27500kg"]
    temporal = ["bus/body", "bus/wheels", "bus/springs", "road",
                *(f"series/{q}" for q in R.SERIES_QUANTITIES)]
    expected = {f"/{r}/{s}" for r in roots for s in temporal}
    have = {e for e, v in data.items() if v["t_ns"].size}
    assert have == expected
    for e in expected:
        assert data[e]["t_ns"].size == rows, e
        np.testing.assert_array_equal(data[e]["t_ns"],
                                      np.round(res.time_s[::k] * 1e9).astype(np.int64))
    for r in roots:
        assert f"/{r}" in data and not data[f"/{r}"]["t_ns"].size  # static only
    assert len(RrdReader(path).blueprints()) == 1
    # the model's axes: x forward, y left, z up (rerun ViewDir Forward=5, Left=4, Up=1)
    np.testing.assert_array_equal(data["/"]["static"]["ViewCoordinates:xyz"], [[5, 4, 1]])


def test_series_equal_simulated_values(recorded):
    res, _, data = recorded
    for i, m in enumerate(MASSES):
        root = "/" + R.run_entity(i, m)
        for q, (_, _, per_corner) in R.SERIES_QUANTITIES.items():
            got = values(data[f"{root}/series/{q}"])
            want = res[q][i, ::10]
            np.testing.assert_array_equal(got, want[:, None] if not per_corner else want)
        static = data[root]["static"]
        assert scalar(static["mass_kg"]) == m
        # peaks are taken over the full-rate data, not the decimated rows
        assert scalar(static["peak_abs_cg_accel_mps2"]) == np.max(np.abs(res["cg_accel_mps2"][i]))
        assert scalar(static["min_spring_height_m"]) == np.min(res["spring_height_m"][i])
        assert scalar(static["max_spring_pressure_pa"]) == np.max(res["spring_pressure_pa"][i])


def test_recording_properties_document_the_decimation(recorded):
    res, _, data = recorded
    prop = data["/__properties/runs"]["static"]
    assert scalar(prop["decimation_step"]) == 10
    assert scalar(prop["display_rate_hz"]) == pytest.approx(100.0)
    assert scalar(prop["timestep_s"]) == res.dt_s
    assert scalar(prop["n_samples"]) == 81
    assert scalar(prop["n_runs"]) == 3
    # speed of the road layout = wheelbase / rear delay = 16.67 m/s
    assert scalar(prop["road_speed_mps"]) == pytest.approx(SPEED)


def test_colours_by_mass(recorded):
    _, _, data = recorded
    want = R.mass_colors(MASSES)
    for i, m in enumerate(MASSES):
        style = data[f"/{R.run_entity(i, m)}/series/deflection_m"]["static"]
        rgba = np.array(style["SeriesLines:colors"], dtype=np.uint32)
        rgb = np.stack([(rgba >> 24) & 255, (rgba >> 16) & 255, (rgba >> 8) & 255], axis=1)
        np.testing.assert_array_equal(rgb, np.tile(want[i], (4, 1)))
        assert style["SeriesLines:names"][0].startswith(f"{i:04d} {m:.0f} kg")


def test_3d_bus_follows_the_simulation(recorded):
    res, _, data = recorded
    mounts = np.stack([XS, YS, np.full(4, R_W + 0.35 - H_CG)], axis=1)
    for i, m in enumerate(MASSES):
        root = "/" + R.run_entity(i, m)
        sl = slice(None, None, 10)
        heave, roll, pitch = (res[c][i, sl] for c in ("heave_m", "roll_rad", "pitch_rad"))
        body = data[f"{root}/bus/body"]
        tr = values(body, "Transform3D:translation")[:, 0]
        np.testing.assert_allclose(tr[:, 2], H_CG + heave, atol=1e-6)
        rot = Rotation.from_quat(values(body, "Transform3D:quaternion")[:, 0])
        ref = Rotation.from_euler("XY", np.stack([roll, -pitch], axis=1))
        assert np.max((rot.inv() * ref).magnitude()) < 1e-6
        # wheels at the hubs, springs from hub to body mount
        hubs = values(data[f"{root}/bus/wheels"], "Cylinders3D:centers")
        np.testing.assert_allclose(hubs[..., 2], R_W + res["wheel_z_m"][i, sl], atol=1e-6)
        np.testing.assert_allclose(hubs[..., 0], np.broadcast_to(XS, hubs.shape[:2]), atol=1e-6)
        springs = values(data[f"{root}/bus/springs"], "LineStrips3D:strips")  # (T, 4, P, 3)
        np.testing.assert_allclose(springs[:, :, 0], hubs, atol=1e-6)
        top = ref.as_matrix()[:, None] @ mounts[None, :, :, None]
        top = top[..., 0] + tr[:, None, :]
        np.testing.assert_allclose(springs[:, :, -1], top, atol=1e-5)
        # the drawn spring stretches by the simulated deflection (small-angle kinematics)
        stretch = springs[:, :, -1, 2] - springs[:, :, 0, 2] - 0.35
        np.testing.assert_allclose(stretch, res["deflection_m"][i, sl], atol=5e-5)
        assert np.ptp(res["deflection_m"][i, sl]) > 5e-3  # the check is not vacuous
        # lanes side by side
        lane = data[root]["static"]["Transform3D:translation"]
        np.testing.assert_allclose(lane, [[0.0, 3.5 * i, 0.0]])


def test_road_profile_under_each_wheel(recorded):
    res, _, data = recorded
    t = res.time_s[::10]
    for i, m in enumerate(MASSES):
        road = data[f"/{R.run_entity(i, m)}/road"]
        shift = values(road, "Transform3D:translation")[:, 0]
        np.testing.assert_allclose(shift[:, 0], -SPEED * t, rtol=1e-6, atol=1e-6)
        strips = np.array(road["static"]["LineStrips3D:strips"], dtype=float)  # (4, T, 3)
        for k in range(4):
            np.testing.assert_allclose(strips[k, :, 2], res["road_m"][i, ::10, k], atol=1e-7)
            np.testing.assert_allclose(strips[k, :, 1], YS[k], atol=1e-6)
            # at time t_j the strip point of t_j sits exactly under wheel k
            np.testing.assert_allclose(strips[k, :, 0] + shift[:, 0], XS[k], atol=1e-4)
        # one road in space: the rear wheels' strip lies on the front wheels' strip (the
        # rear sees the front's road wheelbase / speed later)
        tau = PARAMS.wheelbase_m / SPEED
        after = t >= tau
        for front, rear in ((0, 2), (1, 3)):
            z_front = np.interp(strips[rear, after, 0], strips[front, :, 0], strips[front, :, 2])
            np.testing.assert_allclose(strips[rear, after, 2], z_front, atol=2e-4)
        assert after.sum() > 20 and np.ptp(strips[2, after, 2]) > 0.05


def test_full_rate_and_other_options(tmp_path):
    res = simulate([12_000.0], sine_road(0.02, 1.0), 0.05)
    path = R.record_runs(res, tmp_path / "full.rrd", display_rate_hz=None, lane_spacing_m=0.0,
                         motion_scale=10.0, mass_range_kg=(5_000, 40_000), first_index=7)
    data = read_rrd(path)
    root = "/runs/0007_m12000kg"
    assert data[f"{root}/series/cg_accel_mps2"]["t_ns"].size == res.time_s.size
    np.testing.assert_array_equal(values(data[f"{root}/series/cg_accel_mps2"])[:, 0],
                                  res["cg_accel_mps2"][0])
    tr = values(data[f"{root}/bus/body"], "Transform3D:translation")[:, 0]
    np.testing.assert_allclose(tr[:, 2], H_CG + 10.0 * res["heave_m"][0], atol=1e-6)
    prop = data["/__properties/runs"]["static"]
    assert scalar(prop["decimation_step"]) == 1
    assert scalar(prop["road_speed_mps"]) == pytest.approx(R.DEFAULT_SPEED_MPS)


def test_rerun_cli_verifies_the_file(recorded):
    _, path, _ = recorded
    exe = Path(sys.executable).parent / "rerun"
    proc = subprocess.run([str(exe), "rrd", "verify", str(path)], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr


def test_log_into_a_caller_stream(tmp_path):
    """log_runs never uses the global recording: two streams, two files."""
    res = simulate([10_000.0, 20_000.0], sine_road(0.02, 1.0), 0.1)
    files = []
    for j in range(2):
        rec = rr.RecordingStream(R.APPLICATION_ID, recording_id=f"test-{j}")
        rec.save(tmp_path / f"s{j}.rrd")
        layout = R.log_runs(rec, res, prefix=f"set{j}", display_rate_hz=50.0)
        rec.flush()
        rr.disconnect(recording=rec)
        files.append(tmp_path / f"s{j}.rrd")
        assert layout.decimation_step == 20 and layout.n_samples == 6
        assert layout.entities == (f"set{j}/0000_m10000kg", f"set{j}/0001_m20000kg")
    assert rr.get_global_data_recording() is None
    for j, f in enumerate(files):
        ents = set(read_rrd(f))
        assert f"/set{j}/0001_m20000kg/series/deflection_m" in ents
        assert not any(e.startswith(f"/set{1 - j}/") for e in ents)


def test_record_sets_side_by_side_on_one_scale(tmp_path):
    road = sine_road(0.03, 1.2)
    a = simulate([10_000.0, 12_000.0], road, 0.1)
    b = simulate([12_000.0, 30_000.0], road, 0.1, damping_n_s_per_m=4_000.0)
    path = R.record_sets({"passive": a, "soft": b}, tmp_path / "sets.rrd")
    data = read_rrd(path)
    # same mass, same colour across sets; scale over both sets (10,000..30,000 kg)
    c_a = data["/passive/0001_m12000kg/series/cg_accel_mps2"]["static"]["SeriesLines:colors"]
    c_b = data["/soft/0000_m12000kg/series/cg_accel_mps2"]["static"]["SeriesLines:colors"]
    assert c_a == c_b
    assert scalar(data["/__properties/soft"]["static"]["mass_scale_low_kg"]) == 10_000.0
    # lanes continue: the soft set starts at lane 2
    np.testing.assert_allclose(data["/soft/0001_m30000kg"]["static"]["Transform3D:translation"],
                               [[0.0, 3 * 3.5, 0.0]])
    # softer dampers: the values differ from the passive run of the same mass
    va = values(data["/passive/0001_m12000kg/series/deflection_m"])
    vb = values(data["/soft/0000_m12000kg/series/deflection_m"])
    np.testing.assert_array_equal(vb, b["deflection_m"][0, ::10])
    assert not np.array_equal(va, vb)
    with pytest.raises(ValueError, match="prefix"):
        R.record_sets({"a/b": a}, tmp_path / "bad.rrd")
    with pytest.raises(ValueError, match="empty"):
        R.record_sets({}, tmp_path / "bad.rrd")
    assert _listing(tmp_path) == ["sets.rrd"]


def test_blueprint_groups_quantities():
    bp = R.runs_blueprint(["runs/0000_m9000kg", "runs/0001_m15234kg"])
    horizontal = bp.root_container
    spatial, right = horizontal.contents
    assert type(spatial).__name__ == "Spatial3DView"
    top, tabs = right.contents
    assert type(top).__name__ == "TimeSeriesView"
    assert len(tabs.contents) == 4  # deflection, wheel load, spring height, pressure
    with pytest.raises(ValueError, match="quantity"):
        R.runs_blueprint(["runs/x"], quantities=["speed"])


# --------------------------------------------------------------------------- errors
def _listing(folder: Path) -> list[str]:
    return sorted(os.listdir(folder))


@pytest.fixture(scope="module")
def small_result():
    return simulate([12_000.0], sine_road(0.02, 1.0), 0.05)


def test_missing_folder_and_file_as_folder(tmp_path, small_result):
    with pytest.raises(ValueError, match="does not exist"):
        R.record_runs(small_result, tmp_path / "no" / "such" / "x.rrd")
    (tmp_path / "afile").write_text("x")
    with pytest.raises(ValueError, match="does not exist"):
        R.record_runs(small_result, tmp_path / "afile" / "x.rrd")
    with pytest.raises(ValueError, match="directory"):
        R.record_runs(small_result, tmp_path)
    assert _listing(tmp_path) == ["afile"]


def test_failure_leaves_no_partial_file(tmp_path, small_result, monkeypatch):
    target = tmp_path / "runs.rrd"
    target.write_bytes(b"previous")

    def boom(*a, **k):
        raise RuntimeError("disk on fire")

    monkeypatch.setattr(R, "_send_run_series", boom)
    with pytest.raises(RuntimeError, match="disk on fire"):
        R.record_runs(small_result, target)
    assert _listing(tmp_path) == ["runs.rrd"]
    assert target.read_bytes() == b"previous"  # the old file is untouched


def test_missing_channels_is_a_value_error(tmp_path):
    res = simulate([12_000.0], sine_road(0.02, 1.0), 0.05, channels=["cg_accel_mps2"])
    with pytest.raises(ValueError, match="lacks channel"):
        R.record_runs(res, tmp_path / "x.rrd")
    assert _listing(tmp_path) == []


def test_written_file_has_the_usual_mode(tmp_path, small_result):
    path = R.record_runs(small_result, tmp_path / "m.rrd")
    umask = os.umask(0)
    os.umask(umask)
    assert os.stat(path).st_mode & 0o777 == 0o666 & ~umask


# --------------------------------------------------------------------------- the wrapper
class MiniBusEnv(gym.Env):
    """A minimal bus env over a real BusModel: sine road, active forces, 10 ms steps."""

    metadata: dict = {"render_modes": []}
    frame_skip = 10

    def __init__(self, mass_kg: float = 14_000.0, steps: int = 30) -> None:
        self.bus = BusModel()
        self.bus.set_mass(mass_kg)
        self.data = self.bus.make_data()
        self.steps = steps
        self.road = sine_road(0.03, 1.5)
        self.observation_space = spaces.Box(-np.inf, np.inf, (7,), np.float64)
        self.action_space = spaces.Box(-1.0, 1.0, (4,), np.float32)

    def _obs(self) -> np.ndarray:
        ix = self.bus.index
        return np.concatenate([self.data.qpos[ix.body_dofs], self.data.qpos[ix.wheel_dofs]])

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        if options and "mass_kg" in options:
            self.bus.set_mass(options["mass_kg"])
        self.bus.reset_data(self.data)
        self.k = 0
        return self._obs(), {"mass_kg": self.bus.mass_kg}

    def step(self, action):
        ix, d = self.bus.index, self.data
        dt = self.bus.timestep_s * self.frame_skip
        t0, t1 = d.time, d.time + dt
        q0, q1 = self.road.heights(np.array([t0, t1]))
        d.ctrl[ix.active] = 2_000.0 * np.asarray(action, float)
        d.ctrl[ix.tyre] = (q1 - q0) / dt
        mujoco.mj_step(self.bus.model, d, nstep=self.frame_skip)
        d.act[ix.tyre_act] = q1
        mujoco.mj_forward(self.bus.model, d)
        self.k += 1
        comfort = -float(d.qacc[ix.body_dofs[0]] ** 2)
        effort = -1e-3 * float(np.sum(np.square(action)))
        info = {"reward_comfort": comfort, "reward_effort": effort, "mass_kg": self.bus.mass_kg}
        return self._obs(), comfort + effort, False, self.k >= self.steps, info


def _run_episodes(env, masses, seed=0):
    rng = np.random.default_rng(seed)
    log = []
    for m in masses:
        obs, info = env.reset(options={"mass_kg": m})
        ep = {"obs": [obs], "act": [], "rew": [], "comfort": [], "heave": [], "t": [0.0],
              "defl": []}
        done = False
        while not done:
            a = rng.uniform(-1, 1, 4).astype(np.float32)
            obs, r, term, trunc, info = env.step(a)
            base = env.unwrapped
            ep["obs"].append(obs)
            ep["act"].append(a)
            ep["rew"].append(r)
            ep["comfort"].append(info["reward_comfort"])
            ep["heave"].append(base.data.qpos[base.bus.index.body_dofs[0]])
            ep["t"].append(base.data.time)
            done = term or trunc
        log.append(ep)
    return log


def test_record_episodes_to_file(tmp_path):
    path = tmp_path / "episodes.rrd"
    env = R.RecordEpisodes(MiniBusEnv(), path, label="random")
    log = _run_episodes(env, [11_000.0, 23_000.0])
    assert not path.exists()  # written at close, atomically
    env.close()
    assert _listing(tmp_path) == ["episodes.rrd"]
    data = read_rrd(path)
    assert env.entities == ["episodes/0000_m11000kg", "episodes/0001_m23000kg"]
    assert len(RrdReader(path).blueprints()) == 1
    for i, (root, ep) in enumerate(zip(env.entities, log, strict=True)):
        root = "/" + root
        obs = data[f"{root}/obs"]
        assert obs["t_ns"].size == 31
        np.testing.assert_array_equal(obs["t_ns"], np.round(np.array(ep["t"]) * 1e9))
        np.testing.assert_array_equal(values(obs), np.array(ep["obs"]))
        np.testing.assert_array_equal(values(data[f"{root}/action"]),
                                      np.array(ep["act"], dtype=float))
        assert data[f"{root}/action"]["t_ns"].size == 30
        np.testing.assert_array_equal(values(data[f"{root}/reward/total"])[:, 0], ep["rew"])
        np.testing.assert_array_equal(values(data[f"{root}/reward/comfort"])[:, 0],
                                      ep["comfort"])
        total = values(data[f"{root}/reward/comfort"]) + values(data[f"{root}/reward/effort"])
        np.testing.assert_allclose(total[:, 0], ep["rew"], rtol=0, atol=1e-12)
        tr = values(data[f"{root}/bus/body"], "Transform3D:translation")[:, 0]
        np.testing.assert_allclose(tr[1:, 2], H_CG + np.array(ep["heave"]), atol=1e-6)
        static = data[root]["static"]
        assert scalar(static["mass_kg"]) == [11_000.0, 23_000.0][i]
        assert scalar(static["episode_steps"]) == 30
        assert scalar(static["episode_return"]) == pytest.approx(sum(ep["rew"]))
        assert "random" in data[f"{root}/reward/total"]["static"]["SeriesLines:names"][0]


def test_record_episodes_into_a_stream_and_max_episodes(tmp_path):
    rec = rr.RecordingStream(R.APPLICATION_ID, recording_id="episodes-stream")
    rec.save(tmp_path / "s.rrd")
    env = R.RecordEpisodes(MiniBusEnv(steps=5), rec, prefix="passive", max_episodes=1)
    _run_episodes(env, [12_000.0, 13_000.0])
    env.close()
    rec.flush()
    rr.disconnect(recording=rec)
    data = read_rrd(tmp_path / "s.rrd")
    assert env.episode_count == 1
    assert "/passive/0000_m12000kg/obs" in data
    assert not any(e.startswith("/passive/0001") for e in data)


def test_runs_and_episodes_in_one_atomic_file(tmp_path):
    path = tmp_path / "mixed.rrd"
    rec, pending = R.open_file_stream(path)
    assert pending.tmp.parent == tmp_path and not path.exists()
    R.log_runs(rec, simulate([14_000.0], sine_road(0.03, 1.5), 0.3), prefix="open_loop")
    env = R.RecordEpisodes(MiniBusEnv(steps=10), rec, prefix="policy")
    _run_episodes(env, [14_000.0])
    env.close()
    R.close_file_stream(rec, pending, ok=True)
    assert _listing(tmp_path) == ["mixed.rrd"]
    data = read_rrd(path)
    assert "/open_loop/0000_m14000kg/series/deflection_m" in data
    assert data["/policy/0000_m14000kg/series/deflection_m"]["t_ns"].size == 11
    # discarding: ok=False removes the temporary file and writes nothing
    rec, pending = R.open_file_stream(tmp_path / "discard.rrd")
    R.close_file_stream(rec, pending, ok=False)
    assert _listing(tmp_path) == ["mixed.rrd"]


def test_record_episodes_needs_the_model(tmp_path):
    with pytest.raises(ValueError, match="bus"):
        R.RecordEpisodes(gym.make("CartPole-v1"), tmp_path / "x.rrd")
    assert _listing(tmp_path) == []


def test_record_episodes_of_the_bus_env(tmp_path):
    """The real BusAirSuspension-v0: generic gymnasium API plus env.unwrapped.bus/.data."""
    import busuq.envs  # noqa: F401  (registers the env)

    env = R.RecordEpisodes(gym.make("busuq.envs:BusAirSuspension-v0"), tmp_path / "bus.rrd")
    obs, info = env.reset(seed=3)
    rewards, terms = [], []
    for _ in range(20):
        obs, r, term, trunc, info = env.step(env.action_space.sample())
        rewards.append(r)
        terms.append({k: v for k, v in info.items() if k.startswith("reward_")})
        if term or trunc:
            break
    env.close()
    data = read_rrd(tmp_path / "bus.rrd")
    (root,) = env.entities
    assert root == R.run_entity(0, info["mass_kg"], "episodes")
    np.testing.assert_allclose(values(data[f"/{root}/reward/total"])[:, 0], rewards)
    for name in terms[0]:
        got = values(data[f"/{root}/reward/{name[len('reward_'):]}"])[:, 0]
        np.testing.assert_allclose(got, [t[name] for t in terms])
    assert data[f"/{root}/series/deflection_m"]["t_ns"].size == len(rewards) + 1
