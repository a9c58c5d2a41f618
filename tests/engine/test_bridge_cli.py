"""`vrbi modes` and `vrbi bridge` as a user runs them."""

import json
import subprocess
import sys

import pytest

from vrbi_ros.cli.main import main


def run_json(capsys, argv):
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_modes_bridge_only_json_gives_closed_form(capsys):
    """Exact answer: the bare girder's first vertical, torsion and lateral frequencies
    equal the simply supported closed forms (4.0223, 10.167, 11.846 Hz) within 0.5 %."""
    out = run_json(capsys, ["modes", "--bridge-only", "--json", "--count", "6"])
    assert len(out["frequencies_hz"]) == 6 and len(out["modes"]) == 6
    cf = out["closed_form_first_hz"]
    for kind in ("vertical", "torsion", "lateral"):
        f = next(m["frequency_hz"] for m in out["modes"] if m["kind"] == kind)
        assert f == pytest.approx(cf[kind], rel=5e-3)
    assert cf["vertical"] == pytest.approx(4.0223, rel=1e-4)


def test_modes_track_bridge_lists_kinds(capsys):
    """Exact answer: the track-bridge system's lowest mode is vertical bending, below the
    bare girder's (the rails add mass), and frequencies are sorted."""
    out = run_json(capsys, ["modes", "--json", "--count", "4"])
    f = out["frequencies_hz"]
    assert f == sorted(f)
    assert out["modes"][0]["kind"] == "vertical" and f[0] < 4.0223


def test_bridge_json_keys_and_linearity(capsys, tmp_path):
    """Exact answer: the response starts at rest and the system is linear, so doubling
    the PGA doubles every peak (to 1e-9); JSON keys as documented; --out writes CSV + PNG."""
    base = ["bridge", "--record", "elcentro", "--json"]
    a = run_json(capsys, base + ["--pga", "40"])
    b = run_json(capsys, base + ["--pga", "80", "--out", str(tmp_path)])
    for key in ("peak_midspan_relative_displacement_m", "peak_midspan_absolute_acceleration_mps2"):
        for axis in "yz":
            assert b[key][axis] == pytest.approx(2 * a[key][axis], rel=1e-9, abs=1e-15)
        assert set(b[key]) == {"x", "y", "z"}
    lat = b["peak_ballast_relative_displacement_m"]["lateral"]
    assert lat == pytest.approx(2 * a["peak_ballast_relative_displacement_m"]["lateral"], rel=1e-9)
    assert b["linear_validity"] is (lat < 2e-3)
    assert b["pga_lateral_gal"] == pytest.approx(80.0, rel=1e-12)
    assert sorted(p.rsplit(".", 1)[1] for p in b["outputs"]) == ["csv", "png"]
    header = open(b["outputs"][0]).readline().strip().split(",")
    assert header[0] == "time_s" and "ballast_lateral_rail_deck_m" in header


def test_bridge_damping_off_and_bridge_only(capsys):
    """Exact answer: with --damping 0 the material damping is off (ratio 0 reported) and
    the response is larger than with the default 2.5 %; --bridge-only has no ballast."""
    base = ["bridge", "--record", "elcentro", "--pga", "80", "--json", "--bridge-only"]
    damped = run_json(capsys, base)
    undamped = run_json(capsys, base + ["--damping", "0"])
    assert undamped["damping_ratio"] == 0.0
    assert undamped["peak_midspan_relative_displacement_m"]["z"] > damped["peak_midspan_relative_displacement_m"]["z"]
    assert damped["peak_ballast_relative_displacement_m"] is None


@pytest.mark.parametrize("argv, message", [
    (["bridge", "--record", "nosuch", "--pga", "80"], "unknown record"),
    (["bridge", "--record", "elcentro", "--pga", "-5"], "--pga"),
    (["bridge", "--record", "elcentro", "--damping", "1.5"], "--damping"),
    (["bridge", "--record", "northridge", "--vertical"], "no vertical component"),
    (["bridge", "--record", "elcentro", "--pga-sweep", "80:0:10"], "reversed"),
    (["modes", "--count", "0"], "--count"),
])
def test_bad_input_is_one_line_error(capsys, argv, message):
    """Exact answer: exit status 2 and one line on stderr naming the problem."""
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1


def test_config_typo_names_key_and_file(tmp_path, capsys):
    """Exact answer: an unknown key in the YAML is reported with the key and the file."""
    from vrbi_ros.engine.track_bridge.config import default_config_path
    text = default_config_path().read_text().replace("gauge: 1.5", "guage: 1.5")
    bad = tmp_path / "tb.yaml"
    bad.write_text(text)
    assert main(["modes", "--config", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "rail.guage" in err and str(bad) in err


def test_console_script_runs():
    """Exact answer: the installed `vrbi` entry point answers --version."""
    out = subprocess.run([sys.executable, "-m", "vrbi_ros.cli.main", "--version"], capture_output=True, text=True)
    assert out.returncode == 0 and "vrbi_ros" in out.stdout
