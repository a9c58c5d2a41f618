"""Record readers, the bundled-record registry, config_dir, the errors on malformed files,
and the processing settings (registry ``processing:``, processing_config, resolve_processing)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from vrbi_ros.engine import paths
from vrbi_ros.engine import records as records_module
from vrbi_ros.engine.config import ConfigError
from vrbi_ros.engine.motion import ProcessingConfig
from vrbi_ros.engine.records import (G, Record, RecordError, RecordProcessing, ground_motions_dir, load_record,
                                     processing_config, registry, resolve_processing)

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
    ("nodt.txt", "0.1\n0.2\n", {"units": "g"}, 1, ("--record-dt",)),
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
    ({"units": "g"}, ("--record-dt",)),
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


# --- processing settings: registry `processing:`, processing_config, resolve_processing

TCU_FILE = GM / "ChiChi1999_TCU068_CWB_raw_U-N-E_gal.txt"


def use_registry(tmp_path, monkeypatch, processing: str = "") -> Path:
    """A registry with one record, tcu068 (the bundled file, by absolute path), whose entry
    ends with ``processing`` (YAML lines, indented 4); the bundled registry is not touched."""
    path = tmp_path / "registry.yaml"
    path.write_text(f"records:\n  tcu068:\n    file: {TCU_FILE}\n    description: test\n    format: cwb\n{processing}")
    monkeypatch.setattr(records_module, "ground_motions_dir", lambda: tmp_path)
    return path


def test_bundled_records_keep_the_default_processing():
    """Exact answer: every bundled record, and a file path, gives ProcessingConfig() exactly
    (no registry entry states processing, so every existing result is unchanged)."""
    for name in ("elcentro", "northridge", "tcu068", "TAP012"):
        assert processing_config(name) == ProcessingConfig()
        assert registry()[name.lower()].processing == RecordProcessing()
    assert processing_config(str(TCU_FILE)) == ProcessingConfig()
    assert resolve_processing(TCU_FILE) == ProcessingConfig()


def test_record_processing_bounds_are_processing_config_bounds():
    """Exact answer: RecordProcessing's fields are ProcessingConfig's f1..f4, baseline_order,
    with the same units and bounds."""
    mine = {f.name: f.metadata for f in dataclasses.fields(RecordProcessing)}
    theirs = {f.name: f.metadata for f in dataclasses.fields(ProcessingConfig)}
    assert tuple(mine) == records_module.PROCESSING_KEYS
    for key, meta in mine.items():
        for item in ("unit", "gt", "ge", "lt", "le"):
            assert meta[item] == theirs[key][item], (key, item)


def test_registry_processing_read_back_and_overridden(tmp_path, monkeypatch):
    """Exact answer: the registry's f1 = 0.02, f2 = 0.04, baseline_order 2 come back (f3, f4,
    pad at their defaults); corners= and baseline_order= override them; dt is passed on."""
    use_registry(tmp_path, monkeypatch, "    processing: {f1: 0.02, f2: 0.04, baseline_order: 2}\n")
    assert registry()["tcu068"].processing.given() == {"f1": 0.02, "f2": 0.04, "baseline_order": 2}
    assert processing_config("tcu068") == ProcessingConfig(f1=0.02, f2=0.04, baseline_order=2)
    assert processing_config("TCU068", 0.0025) == ProcessingConfig(dt=0.0025, f1=0.02, f2=0.04, baseline_order=2)
    assert processing_config("tcu068", corners=[0.1, 0.2, 20, 24]) == ProcessingConfig(
        f1=0.1, f2=0.2, f3=20.0, f4=24.0, baseline_order=2)
    assert processing_config("tcu068", baseline_order=0) == ProcessingConfig(f1=0.02, f2=0.04, baseline_order=0)
    assert processing_config(str(TCU_FILE)) == ProcessingConfig()  # a file: the defaults
    assert load_record("tcu068").npts == 18000  # the entry still reads its record


def test_precedence_explicit_over_settings_over_registry_over_defaults(tmp_path, monkeypatch):
    """Exact answer, key by key: f1 from corners (0.01), f2 from corners (0.03); baseline
    order from the settings (3) over the registry (2); f3 = 20 Hz from the registry; dt from
    the settings; pad the default. Without corners, the settings' f2 = 0.06 beats the
    registry's 0.04 while f1 = 0.02 stays the registry's."""
    use_registry(tmp_path, monkeypatch, "    processing: {f1: 0.02, f2: 0.04, f3: 20, f4: 24, baseline_order: 2}\n")
    settings = tmp_path / "proc.yaml"
    settings.write_text("f2: 0.06\nbaseline_order: 3\ndt: 0.0025\n")
    assert resolve_processing("tcu068") == ProcessingConfig(f1=0.02, f2=0.04, f3=20.0, f4=24.0, baseline_order=2)
    assert resolve_processing("tcu068", settings) == ProcessingConfig(
        dt=0.0025, f1=0.02, f2=0.06, f3=20.0, f4=24.0, baseline_order=3)
    assert resolve_processing("tcu068", settings, corners=(0.01, 0.03, 20, 22)) == ProcessingConfig(
        dt=0.0025, f1=0.01, f2=0.03, f3=20.0, f4=22.0, baseline_order=3)
    assert resolve_processing("tcu068", settings, baseline_order=0).baseline_order == 0
    assert resolve_processing("tcu068", {"pad": 30}) == ProcessingConfig(
        f1=0.02, f2=0.04, f3=20.0, f4=24.0, baseline_order=2, pad=30.0)


@pytest.mark.parametrize("processing, key, words", [
    ("{f5: 1.0}", "f5", ("unknown key", "known keys: baseline_order, f1, f2, f3, f4")),
    ("{dt: 0.01}", "dt", ("unknown key",)),
    ("{f2: 0.04}", "f2", ("f2 = 0.04 Hz is not above f1 = 0.05 Hz", "ProcessingConfig default")),
    ("{f1: 0.2, f2: 0.1}", "f2", ("f2 = 0.1 Hz is not above f1 = 0.2 Hz", "records.tcu068.processing.f1")),
    ("{f3: 40}", "f3", ("f3 = 40 Hz is not below f4 = 30 Hz",)),
    ("{f3: 90, f4: 150}", "f4", ("f4 = 150 Hz exceeds the Nyquist frequency 100 Hz", "dt = 0.005 s")),
    ("{f1: -0.1}", "f1", ("out of range", "> 0.0")),
    ("{baseline_order: 4}", "baseline_order", ("out of range", "<= 3")),
    ("{baseline_order: 1.5}", "baseline_order", ("expected an integer",)),
])
def test_bad_registry_processing_names_file_record_and_key(tmp_path, monkeypatch, processing, key, words):
    """Exact answer: a ConfigError (a ValueError) starting '<registry>: key
    'records.tcu068.processing.<key>'' and saying what is wrong; load_record fails alike."""
    path = use_registry(tmp_path, monkeypatch, f"    processing: {processing}\n")
    for call in (registry, lambda: processing_config("tcu068"), lambda: load_record("tcu068")):
        with pytest.raises(ConfigError) as info:
            call()
        message = str(info.value)
        assert message.startswith(f"{path}: key 'records.tcu068.processing.{key}'"), message
        for word in words:
            assert word in message, message


@pytest.mark.parametrize("kwargs, words", [
    ({"corners": [0.05, 0.1, 25]}, ("corners: expected 4 numbers", "got 3 value(s)")),
    ({"corners": "0.05,0.1,25,30"}, ("corners: expected 4 numbers",)),
    ({"corners": [0.1, 0.05, 25, 30]}, ("corners: expected 4 numbers f1 < f2 < f3 < f4",)),
    ({"corners": [0.0, 0.1, 25, 30]}, ("f1 > 0",)),
    ({"corners": [0.05, 0.1, 25, float("nan")]}, ("corners",)),
    ({"corners": [0.05, 0.1, 90, 150]},
     ("corners (f4): Ormsby corner f4 = 150 Hz exceeds the Nyquist frequency 100 Hz",)),
    ({"baseline_order": 4}, ("baseline_order: expected an integer baseline order 0..3, got 4",)),
    ({"baseline_order": 1.0}, ("baseline_order",)),
    ({"baseline_order": True}, ("baseline_order",)),
    ({"dt": 0.0}, ("dt: expected a positive time step [s], got 0.0",)),
    ({"dt": 0.02}, ("dt: dt = 0.02 s puts the Nyquist frequency at 25 Hz, below the Ormsby corner f4 = 30 Hz "
                    "(ProcessingConfig default)",)),
])
def test_processing_config_bad_arguments_name_the_argument(kwargs, words):
    """Exact answer: a one-line ValueError naming the argument and what was expected."""
    with pytest.raises(ValueError) as info:
        processing_config("tcu068", **kwargs)
    for word in words:
        assert word in str(info.value)
    assert "\n" not in str(info.value)


def test_processing_config_unknown_record_and_bad_settings(tmp_path):
    """Exact answer: RecordError naming the input and the known records; settings errors name
    the file and key (unknown key, null, wrong type)."""
    with pytest.raises(RecordError, match=r"unknown record 'tap003'.*elcentro, northridge, tap012, tcu068"):
        processing_config("tap003")
    for text, key, word in (("corner: 1\n", "corner", "unknown key"), ("f1:\n", "f1", "got None"),
                            ("f1: slow\n", "f1", "expected a number"), ("f1: 0.2\n", "f1", "not below f2 = 0.1 Hz")):
        settings = tmp_path / "proc.yaml"
        settings.write_text(text)
        with pytest.raises(ConfigError) as info:
            resolve_processing("tcu068", settings)
        assert str(info.value).startswith(f"{settings}: key '{key}'") and word in str(info.value)


def test_miniseed_written_by_obspy_reads_its_samples(tmp_path):
    """Exact answer: a three-component miniSEED file written with ObsPy reads back its E trace as
    lateral and its Z trace as vertical, sample for sample, in the units given (g)."""
    obspy = pytest.importorskip("obspy")
    rng = np.random.default_rng(3)
    traces = {c: rng.standard_normal(1500) for c in "ENZ"}
    st = obspy.Stream([obspy.Trace(traces[c], header={"delta": 0.01, "channel": f"HN{c}", "station": "VRBI"})
                       for c in "ENZ"])
    path = tmp_path / "my.mseed"
    st.write(str(path), format="MSEED")
    rec = load_record(path, units="g")
    assert rec.dt == 0.01 and set(rec.components) == {"lateral", "vertical"}
    np.testing.assert_array_equal(rec.components["lateral"], traces["E"] * 9.80665)
    np.testing.assert_array_equal(rec.components["vertical"], traces["Z"] * 9.80665)
    assert load_record(path, units="g", horizontal="N").components["lateral"][7] == traces["N"][7] * 9.80665
    bare = load_record(path)                   # no units declared: taken as m/s^2, said so
    assert bare.components["lateral"][0] == traces["E"][0] and "no units" in bare.note


def test_broken_seismic_file_is_named(tmp_path):
    path = tmp_path / "broken.mseed"
    path.write_bytes(b"\0\1\2 not a seed file" * 10)
    with pytest.raises(RecordError, match="broken.mseed: ObsPy cannot read it"):
        load_record(path, units="g")


def test_one_pass_reading_gives_the_line_by_line_numbers(monkeypatch):
    """Exact answer: every bundled record read in one vectorised pass (the default) equals the
    line-by-line reading (which names a wrong line), to the bit, time step included."""
    from vrbi_ros.engine import records as rec

    fast = {name: rec.load_record(name) for name in rec.registry()}
    monkeypatch.setattr(rec, "_table_fast", lambda *a: None)
    monkeypatch.setattr(rec, "_at2_values_fast", lambda *a: None)
    for name, r in fast.items():
        slow = rec.load_record(name)
        assert slow.dt == r.dt and set(slow.components) == set(r.components), name
        for c in r.components:
            np.testing.assert_array_equal(slow.components[c], r.components[c], err_msg=f"{name} {c}")
