import numpy as np
import pytest

from busuq.estimation.logs import (
    HEADER,
    Log,
    crop,
    moving_average_runs,
    preprocess,
    read_log,
    write_log,
)

GOOD = ",".join(HEADER)


def _write(tmp_path, text, name="log.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


def _rows(n=5):
    return "\n".join(f"{0.1 * i:.1f},5.0,100,0,0.1" for i in range(n))


def test_round_trip(tmp_path, road_sim):
    log = road_sim.logs[0]
    p = write_log(log, tmp_path / "a.csv")
    back = read_log(p)
    assert back.mass_kg == pytest.approx(log.mass_kg, abs=0.05)
    np.testing.assert_allclose(back.time_s, log.time_s, atol=5e-4)
    np.testing.assert_allclose(back.speed_mps, log.speed_mps, atol=5e-5)
    np.testing.assert_array_equal(back.motor_torque_nm, log.motor_torque_nm)
    np.testing.assert_array_equal(back.brake, log.brake)
    assert not list(tmp_path.glob(".*tmp"))  # atomic write leaves no temporary


@pytest.mark.parametrize(
    ("text", "row", "column", "rule"),
    [
        (
            "time_s,speed,motor_torque_nm,brake,accel_mps2\n" + _rows(),
            "row 1",
            "#2",
            "header mismatch",
        ),
        (GOOD + ",extra\n" + _rows(), "row 1", "#6", "header mismatch"),
        (
            GOOD + "\n0.0,5.0,100,0,0.1\n0.1,fast,100,0,0.1\n0.2,5,1,0,0",
            "row 3",
            "speed_mps",
            "non-numeric",
        ),
        (
            GOOD + "\n0.0,5.0,100,0,0.1\n0.1,5.0,100,0,nan\n0.2,5,1,0,0",
            "row 3",
            "accel_mps2",
            "NaN",
        ),
        (
            GOOD + "\n0.0,5.0,100,0,0.1\n0.1,5.0,100,0,0.1\n0.1,5,1,0,0",
            "row 4",
            "time_s",
            "not strictly increasing",
        ),
        (
            GOOD + "\n0.0,5.0,100,0,0.1\n0.1,-5.0,100,0,0.1\n0.2,5,1,0,0",
            "row 3",
            "speed_mps",
            ">= 0",
        ),
        (
            GOOD + "\n0.0,5.0,100.5,0,0.1\n0.1,5.0,100,0,0.1\n0.2,5,1,0,0",
            "row 2",
            "motor_torque_nm",
            "integer",
        ),
        (GOOD + "\n0.0,5.0,100,0,0.1\n0.1,5.0,100,2,0.1\n0.2,5,1,0,0", "row 3", "brake", "0 or 1"),
        (
            GOOD + ",mass_kg\n0.0,5.0,100,0,0.1,15000\n0.1,5.0,100,0,0.1,15001\n0.2,5,1,0,0,15000",
            "row 3",
            "mass_kg",
            "constant",
        ),
        (
            GOOD + ",mass_kg\n0.0,5.0,100,0,0.1,150\n0.1,5.0,100,0,0.1,150\n0.2,5,1,0,0,150",
            "row 2",
            "mass_kg",
            "allowed range",
        ),
        (
            GOOD + "\n0.0,5.0,100,0,0.1\n0.1,5.0,100,0\n0.2,5,1,0,0",
            "row 3",
            "<row>",
            "expected 5 cells",
        ),
        ("", "row 1", "<header>", "empty file"),
    ],
)
def test_validation_errors_name_file_row_column_value_rule(tmp_path, text, row, column, rule):
    p = _write(tmp_path, text)
    with pytest.raises(ValueError) as exc:
        read_log(p)
    msg = str(exc.value)
    assert str(p) in msg and row in msg and f"column {column}" in msg and rule in msg
    assert "value" in msg and "\n" not in msg


def test_too_little_valid_driving(tmp_path):
    n = 1500  # 150 s, but braking in the second half and standing in the first 60 s
    t = np.arange(n) * 0.1
    v = np.where(t < 60, 0.0, 8.0)
    br = (t > 100).astype(int)
    log = Log(t, v, np.full(n, 200.0), br, np.zeros(n), source="short.csv")
    with pytest.raises(
        ValueError, match=r"short.csv: row -, column speed_mps/brake.*min_valid_driving"
    ):
        preprocess(log)


def test_removal_rules_counted_and_no_derivative_across_gaps():
    t = np.r_[np.arange(0, 300, 1.0), np.arange(330, 600, 1.0)]  # one 30 s gap
    n = t.size
    v = 5.0 + 0.01 * t
    v[:20] = 0.0
    br = np.zeros(n, int)
    br[100:110] = 1
    log = Log(t, v, np.full(n, 300.0), br, np.full(n, 0.01), source="x")
    p = preprocess(log)
    r = p.removed
    assert r["standstill"] == 20 and r["braking"] == 10
    assert r["gap"] == 3  # the samples either side of the gap and the last sample of the log
    kept = n - r["standstill"] - r["braking"] - r["gap"] - r["short_run"]
    assert kept == p.time_s.size
    # dv/dt is the exact slope (central differences never span the gap; the first sample
    # after the artificial 0 -> 5 m/s step at t = 20 s sees the step)
    np.testing.assert_allclose(p.dvdt_mps2[p.time_s > 20.5], 0.01, atol=1e-12)
    # no valid run crosses the gap
    for rid in np.unique(p.run_id):
        tt = p.time_s[p.run_id == rid]
        assert not (tt.min() < 300 < tt.max())


def test_moving_average_never_spans_runs():
    x = np.r_[np.zeros(5), np.ones(5)]
    run = np.r_[np.zeros(5, int), np.ones(5, int)]
    np.testing.assert_allclose(moving_average_runs(x, run, 3), x)
    y = np.arange(7.0)
    np.testing.assert_allclose(moving_average_runs(y, np.zeros(7, int), 3), y)  # linear kept


def test_crop_keeps_labels(telem_sim):
    lg = telem_sim.logs[0]
    c = crop(lg, 10, 400)
    assert len(c) == 390 and c.time_s[0] == 0.0
    assert c.true_mean_mass_kg() == pytest.approx(np.mean(lg.mass_timeline_kg[10:400]))


def test_row_numbers_count_blank_lines(tmp_path):
    p = _write(tmp_path, GOOD + "\n0.0,5.0,100,0,0.1\n\n0.1,5.0,100,0,0.1\n0.05,5,1,0,0\n")
    with pytest.raises(ValueError, match=r"row 5, column time_s, value 0.05"):
        read_log(p)


def test_a_log_that_is_not_utf8_names_file_row_and_byte(tmp_path):
    """A log saved as Windows-1252 (0x9e is 'ž' there, no UTF-8 start byte)."""
    text = GOOD + "\n" + _rows(3) + "\n0.3,5.0,100,0,0.1 Stra\x9ee\n"
    p = tmp_path / "cp1252.csv"
    p.write_bytes(text.encode("latin-1"))
    with pytest.raises(ValueError) as info:
        read_log(p)
    line = text.split("\n")[4]
    assert str(info.value) == (f"{p}: row 5, byte {line.index(chr(0x9e)) + 1}: not UTF-8 text "
                               "(byte 0x9e: invalid start byte); save the file as UTF-8")


def test_a_utf8_byte_order_mark_is_accepted(tmp_path):
    """Spreadsheet programs write UTF-8 with a BOM; the header still matches."""
    plain = _write(tmp_path, GOOD + "\n" + _rows() + "\n", "plain.csv")
    bom = tmp_path / "bom.csv"
    bom.write_bytes(b"\xef\xbb\xbf" + plain.read_bytes())
    a, b = read_log(plain), read_log(bom)
    np.testing.assert_array_equal(a.time_s, b.time_s)
    np.testing.assert_array_equal(a.accel_mps2, b.accel_mps2)
