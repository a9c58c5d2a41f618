"""``vrbi record list | show | export`` through the real ``vrbi`` entry point."""

from __future__ import annotations

import json

import numpy as np
import pytest

from vrbi_ros.cli import main as cli
from vrbi_ros.cli.record import CSV_HEADER
from vrbi_ros.engine.motion import process_record
from vrbi_ros.engine.records import load_record

JSON_KEYS = {"record", "dt_s", "npts", "duration_s", "scale_factor", "pga_gal", "pgv_mps", "pgd_m", "outputs"}


@pytest.fixture(autouse=True)
def record_command_only(monkeypatch):
    """Only the ``record`` subcommand, so these tests do not depend on the other subcommands."""
    monkeypatch.setattr(cli, "SUBCOMMANDS", {"record": "record"})


def run(capsys, *argv):
    status = cli.main(list(argv))
    out, err = capsys.readouterr()
    return status, out, err


def test_show_writes_png_and_json_summary(tmp_path, capsys):
    """Exact answer: status 0, a PNG file (signature bytes), the JSON keys, lateral PGA 80 gal,
    vertical 80 x (processed vertical / lateral PGA) gal, no temporary file left behind."""
    out = tmp_path / "tcu068.png"
    status, stdout, _ = run(capsys, "record", "show", "tcu068", "--pga", "80", "--out", str(out), "--json")
    assert status == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    info = json.loads(stdout)
    assert JSON_KEYS <= set(info)
    assert info["record"] == "tcu068" and info["outputs"] == [str(out)]
    assert info["pga_gal"]["lateral"] == pytest.approx(80.0, rel=1e-12)
    free = process_record(load_record("tcu068"))
    assert info["pga_gal"]["vertical"] == pytest.approx(80.0 * free.pga[1] / free.pga[2], rel=1e-9)
    assert info["npts"] == free.npts and info["dt_s"] == 0.005
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tcu068.png"]


def test_export_writes_csv_with_exact_header(tmp_path, capsys):
    """Exact answer: header time_s,acc_x,...,disp_z; npts rows; columns equal the engine's motion
    (10 significant digits); the JSON summary names the CSV."""
    out = tmp_path / "elcentro.csv"
    status, stdout, _ = run(capsys, "record", "export", "elcentro", "--pga", "25", "--out", str(out), "--json")
    assert status == 0
    lines = out.read_text().splitlines()
    assert lines[0] == CSV_HEADER == "time_s,acc_x,acc_y,acc_z,vel_x,vel_y,vel_z,disp_x,disp_y,disp_z"
    table = np.loadtxt(out, delimiter=",", skiprows=1)
    motion = process_record(load_record("elcentro"), pga=0.25)
    assert table.shape == (motion.npts, 10)
    np.testing.assert_allclose(table[:, 0], motion.time, rtol=1e-9, atol=1e-12)
    for k, series in enumerate((motion.acc, motion.vel, motion.disp)):
        np.testing.assert_allclose(table[:, 1 + 3 * k:4 + 3 * k], series, rtol=1e-9, atol=1e-9 * np.max(np.abs(series)))
    assert json.loads(stdout)["outputs"] == [str(out)]


def test_list_and_substitute_notice(tmp_path, capsys):
    """Exact answer: the four names listed; tap012's list line and 'show' text say it is a
    substitute for TAP003 and that bi-directional runs need a user vertical."""
    status, stdout, _ = run(capsys, "record", "list")
    assert status == 0
    for name in ("elcentro", "northridge", "tcu068", "tap012"):
        assert name in stdout
    assert "TAP003" in stdout
    status, stdout, _ = run(capsys, "record", "show", "tap012", "--pga", "80", "--out", str(tmp_path / "t.png"))
    assert status == 0
    assert "SUBSTITUTE" in stdout and "TAP003" in stdout and "vertical" in stdout
    assert "PGA 80.00 gal" in stdout


def test_text_record_with_dt_units_and_vertical(tmp_path, capsys):
    """Exact answer: a one-column record plus a vertical file -> two components, lateral 80 gal."""
    t = np.arange(0.0, 20.0, 0.01)
    burst = np.sin(np.pi * t / 20.0) ** 2 * np.sin(2 * np.pi * 2.0 * t)
    (tmp_path / "h.txt").write_text("\n".join(f"{x:.8f}" for x in 0.1 * burst))
    (tmp_path / "v.txt").write_text("\n".join(f"{x:.8f}" for x in 0.05 * burst))
    status, stdout, _ = run(capsys, "record", "export", str(tmp_path / "h.txt"), "--dt", "0.01", "--units", "g",
                            "--vertical", str(tmp_path / "v.txt"), "--pga", "80", "--out", str(tmp_path / "m.csv"),
                            "--json")
    assert status == 0
    info = json.loads(stdout)
    assert info["pga_gal"]["lateral"] == pytest.approx(80.0, rel=1e-12)
    assert info["pga_gal"]["vertical"] == pytest.approx(40.0, rel=1e-3)


def test_unknown_record_is_one_line_error_listing_known_names(tmp_path, capsys):
    """Exact answer: exit status 2, one stderr line naming the input and the known records,
    and no output file."""
    out = tmp_path / "x.png"
    status, stdout, err = run(capsys, "record", "show", "nosuch", "--out", str(out))
    assert status == 2 and stdout == ""
    assert err.count("\n") == 1 and "nosuch" in err
    for name in ("elcentro", "northridge", "tap012", "tcu068"):
        assert name in err
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_malformed_file_is_one_line_error(tmp_path, capsys):
    """Exact answer: exit status 2, one stderr line with '<file>:<line>:'."""
    bad = tmp_path / "bad.AT2"
    bad.write_text("PEER\nX, Y, Z\nUNITS OF G\nNPTS=  3, DT= .01 SEC\n0.1 0.2\n")
    status, _, err = run(capsys, "record", "export", str(bad), "--out", str(tmp_path / "o.csv"))
    assert status == 2 and err.count("\n") == 1 and f"{bad}:5:" in err
    assert not (tmp_path / "o.csv").exists()
