"""busuq.utils.textio: user files that are not UTF-8 (or not JSON) are errors naming file,
row and byte."""

from __future__ import annotations

import shutil

import pytest

from busuq.cli import main
from busuq.utils.textio import decode_text, read_json, read_text


def test_place_of_the_first_bad_byte_counts_lines_and_bytes() -> None:
    data = "a,b\r\n1,2\r\n3,\u00e9x\r\n".encode("cp1252")  # é is 0xe9 in cp1252
    with pytest.raises(ValueError) as info:
        decode_text(data, "f.csv")
    # row 3; byte 3 of that line ("3," then 0xe9); 0xe9 starts a 3-byte sequence, 'x' breaks it
    assert str(info.value) == ("f.csv: row 3, byte 3: not UTF-8 text (byte 0xe9: invalid "
                               "continuation byte); save the file as UTF-8")


def test_a_truncated_sequence_at_the_end_and_the_bom_offset() -> None:
    data = b"\xef\xbb\xbfx,y\n1,\xe2\x82"  # BOM, then a euro sign cut after 2 of its 3 bytes
    with pytest.raises(ValueError) as info:
        decode_text(data, "g.csv", line_word="line")
    assert str(info.value).startswith("g.csv: line 2, byte 3: not UTF-8 text "
                                      "(bytes 0xe2 0x82: unexpected end of data)")
    assert decode_text(b"\xef\xbb\xbfx,y\n1,\xe2\x82\xac", "g.csv") == "x,y\n1,\u20ac"
    assert decode_text(b"", "empty.csv") == ""


def test_read_text_keeps_newlines_and_read_json_names_line_and_column(tmp_path) -> None:
    p = tmp_path / "t.csv"
    p.write_bytes(b"a\r\nb\n")
    assert read_text(p) == "a\r\nb\n"  # the csv module sees the file's own line ends
    j = tmp_path / "c.json"
    j.write_text('{"a": 1,\n "b": }\n')
    with pytest.raises(ValueError) as info:
        read_json(j)
    assert str(info.value) == f"{j}: line 2, column 7: not valid JSON (Expecting value)"
    j.write_text('{"a": [1, 2]}')
    assert read_json(j) == {"a": [1, 2]}
    with pytest.raises(FileNotFoundError):
        read_json(tmp_path / "absent.json")


def test_a_model_directory_with_a_bad_config_is_one_line_naming_it(tmp_path, capsys) -> None:
    from busuq.assets import path as asset_path

    model = tmp_path / "model"
    shutil.copytree(asset_path("estimation", "pretrained"), model)
    cfg = model / "config.json"
    data = cfg.read_bytes().replace(b'"', b"\x93", 1)  # a cp1252 curly quote
    cfg.write_bytes(data)
    at = data.index(b"\x93")
    line, byte = data.count(b"\n", 0, at) + 1, at - data.rfind(b"\n", 0, at)
    log = tmp_path / "log.csv"
    log.write_text("time_s,speed_mps,motor_torque_nm,brake,accel_mps2\n0,1,2,0,0\n")
    code = main(["estimate", "predict", "--model", str(model), "--csv", str(log)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "\n" not in err
    assert err == (f"busuq estimate: error: {cfg}: line {line}, byte {byte}: not UTF-8 text "
                   "(byte 0x93: "
                   "invalid start byte); save the file as UTF-8")


def test_a_policy_folder_with_broken_json_is_one_line_naming_it(tmp_path, capsys) -> None:
    from busuq.assets import path as asset_path

    policy = tmp_path / "policy"
    shutil.copytree(asset_path("policies", "ppo_semi_active"), policy)
    (policy / "config.json").write_text('{"algo": "ppo",\n')
    code = main(["evaluate", "--policy", str(policy), "--episodes", "1", "--json"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "\n" not in err
    assert err.startswith(f"busuq evaluate: error: {policy / 'config.json'}: line 2, column 1: "
                          "not valid JSON")
