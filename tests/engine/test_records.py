"""Record readers, the bundled-record registry, config_dir, and the errors on malformed files."""

from __future__ import annotations

import numpy as np
import pytest

from vrbi_ros.engine import paths
from vrbi_ros.engine.records import G, Record, RecordError, ground_motions_dir, load_record, registry

GAL = 0.01  # [m/s^2]
GM = ground_motions_dir()

# file, reader options, dt [s], points, PGA [gal] by component: config/ground_motions/PROVENANCE.md
BUNDLED = [
    ("ElCentro1940_NS_Peknold_dt0.02.AT2", {}, 0.02, 1559, {"lateral": 312.7}),
    ("ElCentro1940_NS_IELC180_PEER-PEA.AT2", {}, 0.01, 4000, {"lateral": 306.8}),
    ("Northridge1994_Newhall-FireSta_360_RSN1044_NGAW2.AT2", {}, 0.02, 2000, {"lateral": 579.0}),
    ("ChiChi1999_TCU068_CWB_raw_U-N-E_gal.txt", {}, 0.005, 18000, {"lateral": 501.6, "vertical": 519.4}),
    ("ChiChi1999_TCU068_CWB_raw_U-N-E_gal.txt", {"horizontal": "N"}, 0.005, 18000, {"lateral": 361.9}),
    ("ChiChi1999_TCU068_EW_g_1col.txt", {"dt": 0.005, "units": "g"}, 0.005, 18000, {"lateral": 501.6}),
    ("ChiChi1999_TCU068_V_g_1col.txt", {"dt": 0.005, "units": "g"}, 0.005, 18000, {"lateral": 519.4}),
    ("ChiChi1999_TAP012_EW.AT2", {}, 0.005, 25400, {"lateral": 97.7}),
    ("other_versions/ElCentro1940_NS_RSN6_IMPVALL.I_I-ELC180_NGAW2.AT2", {}, 0.01, 5372, {"lateral": 275.4}),
    ("other_versions/ChiChi1999_TCU068_EW_pyslammer_TCU068-090.csv", {"units": "g"}, 0.005, 13102, {"lateral": 555.0}),
]


@pytest.mark.parametrize("name, options, dt, npts, pga_gal", BUNDLED, ids=[f"{b[0]}{b[1] or ''}" for b in BUNDLED])
def test_bundled_file_parses_with_provenance_figures(name, options, dt, npts, pga_gal):
    """Exact answer: dt and point count of PROVENANCE.md exactly, each PGA within 0.1 %."""
    rec = load_record(GM / name, **options)
    assert rec.dt == dt
    assert rec.npts == npts
    for component, pga in pga_gal.items():
        assert rec.pga(component) / GAL == pytest.approx(pga, rel=1e-3)


def test_registry_names_and_their_files():
    """Exact answer: the four names; elcentro is the PEER-PEA file; tcu068 has E-W + U; tap012
    is E-W only and says, in its note, that it substitutes TAP003 and needs a user vertical."""
    entries = registry()
    assert set(entries) == {"elcentro", "northridge", "tcu068", "tap012"}
    assert entries["elcentro"].file == "ElCentro1940_NS_IELC180_PEER-PEA.AT2"
    tcu = load_record("tcu068")
    assert set(tcu.components) == {"lateral", "vertical"}
    raw = np.loadtxt(GM / "ChiChi1999_TCU068_CWB_raw_U-N-E_gal.txt", comments="#")
    np.testing.assert_array_equal(tcu.components["lateral"], raw[:, 3] * GAL)  # E column
    np.testing.assert_array_equal(tcu.components["vertical"], raw[:, 1] * GAL)  # U column
    tap = load_record("tap012")
    assert set(tap.components) == {"lateral"}
    assert entries["tap012"].substitute_for == "TAP003"
    for word in ("SUBSTITUTE", "TAP003", "vertical"):
        assert word in tap.note
    assert tcu.metadata["station"] == "TCU068" and tap.metadata["station"] == "TAP012"


def test_registry_name_case_insensitive_and_units_converted():
    """Exact answer: 'ElCentro' is elcentro; AT2 values in g times 9.80665 m/s^2."""
    rec = load_record("ElCentro")
    assert rec.name == "elcentro" and rec.units == "g"
    first = float(open(GM / "ElCentro1940_NS_IELC180_PEER-PEA.AT2").read().splitlines()[4].split()[0])
    assert rec.components["lateral"][0] == first * G


def test_unknown_record_lists_known_names():
    """Exact answer: RecordError (a ValueError) naming the input and the four known records."""
    with pytest.raises(RecordError) as info:
        load_record("tap003")
    assert isinstance(info.value, ValueError)
    message = str(info.value)
    assert "'tap003'" in message and "\n" not in message
    for name in ("elcentro", "northridge", "tap012", "tcu068"):
        assert name in message


def test_free_form_old_peer_header_with_crlf(tmp_path):
    """Exact answer: header '5  0.01000  NPTS, DT' gives dt = 0.01 s and the five values x g."""
    path = tmp_path / "old.AT2"
    path.write_bytes(b"PEER STRONG MOTION DATABASE RECORD\r\nEVENT, STATION, 090\r\n"
                     b"ACCELERATION TIME HISTORY IN UNITS OF G\r\n"
                     b"    5    0.01000    NPTS, DT\r\n 0.1 -0.2 0.3\r\n 0.4E-01 -.5\r\n")
    rec = load_record(path)
    assert rec.dt == 0.01
    np.testing.assert_array_equal(rec.components["lateral"], np.array([0.1, -0.2, 0.3, 0.04, -0.5]) * G)
    assert rec.metadata["station"] == "STATION" and rec.metadata["component"] == "090"


def test_two_column_text_and_separate_vertical_file(tmp_path):
    """Exact answer: dt read from the time column (0.02 s); the vertical file's 3 values padded
    with one zero to the lateral's 4; m/s2 values unchanged."""
    lateral = tmp_path / "lat.csv"
    lateral.write_text("# time, acc\n0.00, 1.0\n0.02, 2.0\n0.04, -1.0\n0.06, 0.5\n")
    vertical = tmp_path / "ver.txt"
    vertical.write_text("0.5\n-0.5\n0.25\n")
    rec = load_record(lateral, units="m/s2", dt=0.02, vertical=vertical)
    assert rec.dt == 0.02
    np.testing.assert_array_equal(rec.components["lateral"], [1.0, 2.0, -1.0, 0.5])
    np.testing.assert_array_equal(rec.components["vertical"], [0.5, -0.5, 0.25, 0.0])


def test_separate_vertical_with_other_step_is_refused(tmp_path):
    """Exact answer: RecordError naming the vertical file and both steps."""
    vertical = tmp_path / "ver.txt"
    vertical.write_text("0.00 0.1\n0.01 0.2\n")
    with pytest.raises(RecordError, match=r"ver\.txt: time step 0\.01 s differs .* 0\.005 s"):
        load_record("tcu068", vertical=vertical, units="g")


def test_units_option_applies_to_text_only(tmp_path):
    """Exact answer: tap012 stays in g (PGA 97.7 gal) while its text vertical is read in gal."""
    vertical = tmp_path / "ver.txt"
    vertical.write_text("50.0\n-20.0\n")
    rec = load_record("tap012", vertical=vertical, dt=0.005, units="gal")
    assert rec.pga("lateral") / GAL == pytest.approx(97.7, rel=1e-3)
    assert rec.pga("vertical") == 0.5
    assert rec.components["vertical"].size == rec.npts


# --- malformed inputs: each error names the file and the line (file:line:) and what was expected

AT2_HEAD = "PEER STRONG MOTION DATABASE RECORD\nEVENT, STATION, 090\nACCELERATION IN UNITS OF G\n"
CWB_HEAD = ("#StationCode: XYZ\n#SampleRate(Hz): 200\n#AmplitudeUnit:  gal. DCoffset(corr)\n"
            "#DataSequence: Time U(+); N(+); E(+)\n")

MALFORMED = [
    # name, content, reader options, line, words expected in the message
    ("truncated.AT2", AT2_HEAD + "NPTS=  10, DT= .01000 SEC\n 0.1 0.2 0.3 0.4\n 0.5 0.6\n", {}, 6,
     ("expected 10 values", "ends after 6")),
    ("token.AT2", AT2_HEAD + "NPTS=  4, DT= .01000 SEC\n 0.1 0.2\n 0.3 O.4\n", {}, 6, ("'O.4'",)),
    ("npts_small.AT2", AT2_HEAD + "NPTS=  3, DT= .01000 SEC\n 0.1 0.2\n 0.3 0.4\n", {}, 6,
     ("expected 3 values", "count to 4")),
    ("zero_dt.AT2", AT2_HEAD + "NPTS=  2, DT= .00000 SEC\n 0.1 0.2\n", {}, 4, ("DT > 0",)),
    ("negative_dt.AT2", AT2_HEAD + "   2   -0.01   NPTS, DT\n 0.1 0.2\n", {}, 4, ("DT > 0",)),
    ("bad_header.AT2", AT2_HEAD + "NPTS: 2 DT .01\n 0.1 0.2\n", {}, 4, ("expected 'NPTS=",)),
    ("nan.txt", "0.1\n0.2\nnan\n0.4\n", {"dt": 0.01, "units": "g"}, 3, ("finite",)),
    ("inf.cwb", CWB_HEAD + "0.000 0.1 0.2 0.3\n0.005 0.1 inf 0.3\n", {}, 6, ("finite",)),
    ("columns.cwb", CWB_HEAD + "0.000 0.1 0.2 0.3\n0.005 0.1 0.2\n", {}, 6, ("4 columns", "got 3")),
    ("units.cwb", CWB_HEAD.replace("gal.", "furlongs") + "0.000 0.1 0.2 0.3\n0.005 0.1 0.2 0.3\n", {}, 3,
     ("unknown units 'furlongs'", "gal")),
    ("rate.cwb", CWB_HEAD + "0.000 0.1 0.2 0.3\n0.010 0.1 0.2 0.3\n", {}, 2, ("sample rate",)),
    ("gap.csv", "0.00,1\n0.01,2\n0.02,3\n0.04,4\n0.05,5\n", {"units": "gal"}, 4, ("uniform", "t=0.04")),
    ("backwards.txt", "0.00 1\n0.01 2\n0.00 3\n", {"units": "gal"}, 3, ("uniform",)),
    ("three.txt", "0.00 1 2\n", {"units": "gal"}, 1, ("one column", "got 3")),
    ("empty.txt", "", {"dt": 0.01, "units": "g"}, 1, ("empty file",)),
    ("comments.txt", "# only\n# comments\n", {"dt": 0.01, "units": "g"}, 2, ("only comments",)),
    ("nodt.txt", "0.1\n0.2\n", {"units": "g"}, 1, ("pass dt",)),
]


@pytest.mark.parametrize("name, content, options, line, words", MALFORMED, ids=[m[0] for m in MALFORMED])
def test_malformed_file_error_names_file_and_line(tmp_path, name, content, options, line, words):
    """Exact answer: RecordError whose message contains '<path>:<line>:' and what was expected."""
    path = tmp_path / name
    path.write_text(content)
    with pytest.raises(RecordError) as info:
        load_record(path, **options)
    message = str(info.value)
    assert f"{path}:{line}:" in message
    for word in words:
        assert word in message


@pytest.mark.parametrize("options, words", [
    ({"units": "furlongs", "dt": 0.01}, ("unknown units 'furlongs'",)),
    ({"units": "g"}, ("pass dt",)),
    ({"dt": 0.01}, ("no units",)),
    ({"dt": 0.0, "units": "g"}, ("dt=0.0", "positive")),
    ({"dt": -0.01, "units": "g"}, ("positive",)),
])
def test_bad_user_options_name_the_file(tmp_path, options, words):
    """Exact answer: RecordError naming the file and the faulty option."""
    path = tmp_path / "plain.txt"
    path.write_text("0.1\n0.2\n")
    with pytest.raises(RecordError) as info:
        load_record(path, **options)
    assert str(path) in str(info.value)
    for word in words:
        assert word in str(info.value)


def test_record_arrays_are_read_only():
    """Exact answer: writing into a Record's component raises ValueError (frozen data)."""
    rec = Record(name="syn", source=None, dt=0.01, components={"lateral": [1.0, 2.0]}, units="m/s2")
    with pytest.raises(ValueError):
        rec.components["lateral"][0] = 3.0


# --- config_dir

def test_config_dir_in_source_tree():
    """Exact answer: <repo>/config, holding ground_motions/registry.yaml."""
    repo = paths._PACKAGE_DIR.parent
    assert paths.config_dir() == repo / "config"
    assert (paths.config_dir() / "ground_motions" / "registry.yaml").is_file()


def test_config_dir_installed_layout(tmp_path, monkeypatch):
    """Exact answer: <prefix>/share/vrbi_ros/config for a package in <prefix>/lib/.../site-packages."""
    package = tmp_path / "lib" / "python3.11" / "site-packages" / "vrbi_ros"
    package.mkdir(parents=True)
    (tmp_path / "share" / "vrbi_ros" / "config").mkdir(parents=True)
    monkeypatch.setattr(paths, "_PACKAGE_DIR", package)
    assert paths.config_dir() == tmp_path / "share" / "vrbi_ros" / "config"
