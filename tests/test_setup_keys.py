"""A misspelt setup key, in any table, is refused naming the file and the key, with the key it likely meant."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from calib.cli import app
from calib.errors import SetupError
from calib.measurements.kinds import KINDS, kind_of
from calib.model.bundled import example_robot_data_dir
from calib.model.rig import load_rig

PR2 = example_robot_data_dir() / "pr2_description/urdf/pr2.urdf"
TOOL = "l_gripper_tool_frame"

POINTS = f'''# PR2 left arm, one tracker marker on the gripper.
[measurement]
kind = "points"
markers = {{ m1 = "{TOOL}" }}
sigma = 0.0001            # [m]

[chain]
base = "torso_lift_link"

[parameters]
preset = "full"
'''

NAMED = POINTS.replace("[measurement]", "[measurement.tracker]")

SPOTS = f'''[module]
mount = "{TOOL}"
xyz = [0.0, 0.0, 0.05]
lasers = ["l1"]
laser_rpy = [[0.0, 0.0, 0.0]]

[screen]
xyz = [1.5, 0.0, 0.5]
center = [0.0, 0.0]
size = [3.0, 2.5]

[chain]
base = "torso_lift_link"
'''

# (what, setup text, the key named, the spelling suggested)
CASES = [
    ("measurement", POINTS.replace("sigma =", "sigmaa ="), "measurement.sigmaa", "sigma"),
    ("measurement, a key of every kind", POINTS.replace("sigma =", "limit_tolerence = 0.01\nsigma ="),
     "measurement.limit_tolerence", "limit_tolerance"),
    ("measurement.NAME", NAMED.replace("sigma =", "sigmaa ="), "measurement.tracker.sigmaa", "sigma"),
    ("measurement.NAME's kind", NAMED.replace('kind = "points"', 'kindd = "points"'), "measurement.tracker.kindd",
     "kind"),
    ("measurement's kind", POINTS.replace('kind = "points"', 'kindd = "points"'), "measurement.kindd", "kind"),
    ("measurement's link key", POINTS.replace("markers =", "markrs ="), "measurement.markrs", "markers"),
    ("measurement's link key (plane)", POINTS.replace('kind = "points"\nmarkers = { m1', 'kind = "plane"\npoint_lnk = "'
                                                      f'{TOOL}"\n# {{ m1'), "measurement.point_lnk", "point_link"),
    ("parameters", POINTS.replace('preset = "full"', 'preest = "full"'), "parameters.preest", "preset"),
    ("prior", POINTS + '\n[prior]\nsigmaa = { "l_shoulder_pan_joint.x" = 0.001 }\n', "prior.sigmaa", "sigma"),
    ("prior, a top-level table", POINTS + '\n[priorr]\nscale = "setup"\n', "priorr", "prior"),
    ("chain", POINTS.replace('base = "torso', 'bse = "torso'), "chain.bse", "base"),
    ("noise", POINTS + '\n[noise]\nmodel = "gauss"\nsigmaa = 0.001\n', "noise.sigmaa", "sigma"),
    ("sampling", POINTS + "\n[sampling]\nrangs = {}\n", "sampling.rangs", "ranges"),
    ("module", SPOTS.replace("lasers =", "laser = ['l1']\nlasers ="), "module.laser", "lasers"),
    ("screen", SPOTS.replace("center =", "centre ="), "screen.centre", "center"),
    ("spots", SPOTS + "\n[spots]\nmin_contrst = 0.2\n", "spots.min_contrst", "min_contrast"),
    ("camera", SPOTS + '\n[camera]\ncalibraton = "camera.toml"\n', "camera.calibraton", "calibration"),
]


def _load(tmp_path, text: str):
    path = tmp_path / "pr2.toml"
    path.write_text(text)
    return path, lambda: kind_of(load_rig(PR2, path))


@pytest.mark.parametrize("what, text, key, meant", CASES, ids=[c[0] for c in CASES])
def test_a_misspelt_key_names_the_file_the_key_and_the_likely_one(tmp_path, what, text, key, meant):
    path, load = _load(tmp_path, text)
    with pytest.raises(SetupError) as err:
        load()
    assert err.value.key == key and err.value.path == path
    assert f"Did you mean '{meant}'?" in str(err.value) or f"did you mean '{meant}'?" in str(err.value), str(err.value)


CHAIN_END = {"points": ("markers", f'{{ m1 = "{TOOL}" }}'), "sockets": ("point_link", f'"{TOOL}"'),
             "poses": ("tool_link", f'"{TOOL}"'), "plane": ("point_link", f'"{TOOL}"'),
             "flush": ("contact_link", f'"{TOOL}"')}


@pytest.mark.parametrize("kind", sorted(set(KINDS) - {"spots"}))
def test_every_kind_suggests_its_own_keys(tmp_path, kind):
    """The registry checks every kind's table against the kind's keys (``_KEYS``), its chain end's key aside."""
    assert set(CHAIN_END) == set(KINDS) - {"spots"}  # a new kind gets a row here
    end, value = CHAIN_END[kind]
    _, load = _load(tmp_path, f'[measurement]\nkind = "{kind}"\n{end} = {value}\nsigmaa = 0.001\n')
    with pytest.raises(SetupError, match=r"unknown key 'measurement.sigmaa' for kind = \"%s\". Did you mean 'sigma'\?"
                       % kind) as err:
        load()
    assert err.value.key == "measurement.sigmaa" and "limit_tolerance" in err.value.hint


def test_a_key_no_kind_reads_is_refused_without_a_guess(tmp_path):
    _, load = _load(tmp_path, POINTS.replace("sigma =", "colour = 3\nsigma ="))
    with pytest.raises(SetupError, match="unknown key 'measurement.colour' for kind = \"points\".") as err:
        load()
    assert "Did you mean" not in str(err.value) and "Known keys in [measurement]: kind," in err.value.hint


@pytest.mark.parametrize("text, key, meant", [(POINTS.replace("sigma =", "sigmaa ="), "measurement.sigmaa", "sigma"),
                                              (NAMED.replace("sigma =", "sigmaa ="), "measurement.tracker.sigmaa",
                                               "sigma")])
def test_cli_exits_2_naming_the_file_and_the_key(tmp_path, text, key, meant):
    path, _ = _load(tmp_path, text)
    result = CliRunner().invoke(app, ["simulate", "--urdf", str(PR2), "--setup", str(path), "--poses", "5",
                                      "--out", str(tmp_path / "x.csv")], env={"COLUMNS": "400"})
    assert result.exit_code == 2, result.output
    text = " ".join(result.output.split())
    assert f"{path}, key '{key}': unknown key '{key}'" in text and f"Did you mean '{meant}'?" in text
    assert "Traceback" not in result.output


BAD_VALUES = {  # kind: (the set's table after `kind = ...`, the key of the bad value)
    "points": (f'markers = {{ m1 = "{TOOL}" }}\noffsets = {{ m1 = [1, 2] }}\n', "offsets.m1"),
    "sockets": (f'point_link = "{TOOL}"\ndistances = [["a", "a", 0.1]]\n', "distances"),
    "poses": (f'tool_link = "{TOOL}"\nsigma_angle = -1\n', "sigma_angle"),
    "plane": (f'point_link = "{TOOL}"\noffset = [1, 2]\n', "offset"),
    "flush": (f'contact_link = "{TOOL}"\nsigma_angle = -1\n', "sigma_angle"),
}


@pytest.mark.parametrize("named", [False, True], ids=["measurement", "measurement.NAME"])
@pytest.mark.parametrize("kind", sorted(set(KINDS) - {"spots"}))
def test_a_bad_value_names_its_own_sets_table(tmp_path, kind, named):
    """A value a kind refuses is named in the set's own table: ``measurement.touch.offset`` in a setup of named
    sets, ``measurement.offset`` in a single ``[measurement]``; the file too, exit code 2 from the CLI."""
    assert set(BAD_VALUES) == set(KINDS) - {"spots"}  # a new kind gets a row here
    body, key = BAD_VALUES[kind]
    table = "measurement.touch" if named else "measurement"
    path, load = _load(tmp_path, f'[{table}]\nkind = "{kind}"\n{body}')
    rig = load_rig(PR2, path)
    with pytest.raises(SetupError) as err:
        kind_of(rig).options(rig)  # the kind's own reading of its table
    assert err.value.key == f"{table}.{key}" and err.value.path == path, str(err.value)
    assert f"'{table}.{key}" in err.value.message
    result = CliRunner().invoke(app, ["analyze", "--urdf", str(PR2), "--setup", str(path), "--poses", "10"])
    assert result.exit_code == 2 and "Traceback" not in result.output
    assert f"key '{table}.{key}'" in " ".join(result.output.split())
