"""The setups calib writes are the user's files with new values: comments, key order and layout kept."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import tomllib

from calib.analysis.base_parameters import write_base_setup
from calib.model.bundled import example_robot_data_dir
from calib.model.rig import load_rig
from calib.model.setup_file import parse_setup_text
from calib.model.setup_text import edit_setup
from calib.model.transforms import homogeneous, rpy_matrix
from calib.model.urdf_writer import calibrated_setup, calibrated_urdf

PANDA = example_robot_data_dir() / "panda_description/urdf/panda.urdf"

SETUP = '''# My Panda rig: measured on 2026-12-01 with calipers.
description = "Panda, three beams"   # shown nowhere
# The wall screen.
screen = { xyz = [1.2, 0.0, 0.5], center = [0.0, 0.0], size = [3.0, 2.5] }

[module]
mount = "panda_link8"                 # the flange
xyz = [0.0, 0.0,   0.05]              # [m] from the drawing
rpy = [
    0.0,   # roll
    0.0,   # pitch
    0.0,   # yaw
]
lasers = ["l1", "l2", "l3"]
laser_rpy = [[-0.5235987755982988, 0.0, 0.0],   # l1
             [0.0, -0.5235987755982988, 0.0],   # l2
             [0.5235987755982988, 0.0, 0.0]]    # l3

[parameters]
preset = "custom"     # the module and three joints
error_model = "euler"
estimate = ["panda_joint1.x", "panda_joint1.z",
            "module.x", "module.z", "module.alpha", "module.beta"]  # the module's four

[noise]
model = "uniform"
half_width = 0.002    # [m]
'''


@pytest.fixture
def rig(tmp_path):
    path = tmp_path / "rig.toml"
    path.write_text(SETUP)
    return load_rig(PANDA, path)


def _body(text: str) -> list[str]:
    """The lines after calib's header comment."""
    lines = text.splitlines()
    assert lines[0].startswith("# Calibrated by calib")
    return lines[1:]


def test_calibrated_setup_keeps_the_file_and_changes_the_module_numbers(rig):
    """Every line but the module's numbers is the user's, byte for byte; the numbers are the actual placement."""
    dk = np.zeros(len(rig.parameters))
    dk[rig.parameters.names.index("module.x")] = 0.003
    dk[rig.parameters.names.index("module.alpha")] = 0.01
    text = calibrated_setup(rig, dk)
    body, original = _body(text), SETUP.splitlines()
    assert len(body) == len(original)
    changed = [i for i, (a, b) in enumerate(zip(body, original)) if a != b]
    numbers = {original.index(line) for line in original if line.startswith("xyz = [0.0")
               or line.endswith(("# roll", "# pitch", "# yaw"))}
    assert {original.index('xyz = [0.0, 0.0,   0.05]              # [m] from the drawing'),
            original.index("    0.0,   # roll")} <= set(changed) <= numbers
    for i in changed:  # the comments and the layout around the numbers stay
        assert re.sub(r"-?[0-9][0-9.e+-]*", "N", body[i]) == re.sub(r"-?[0-9][0-9.e+-]*", "N", original[i])
    setup = parse_setup_text(text)
    M = rig.actual_placements(dk)[-1]
    np.testing.assert_allclose(homogeneous(rpy_matrix(setup.module.rpy), setup.module.xyz), M, atol=1e-15)
    assert "inline" not in text and "screen = { xyz = [1.2, 0.0, 0.5]" in text


def test_calibrated_setup_leaves_values_the_calibration_did_not_change(rig):
    """No module error: the body is the user's file exactly; only a translation: rpy's text stays."""
    dk = np.zeros(len(rig.parameters))
    assert "\n".join(_body(calibrated_setup(rig, dk))) + "\n" == SETUP
    dk[rig.parameters.names.index("module.z")] = -0.002
    text = calibrated_setup(rig, dk)
    assert text.splitlines()[0].startswith("# Calibrated by calib: module.xyz holds")
    assert "    0.0,   # roll" in text and "xyz = [0.0, 0.0,   0.048]" in text


def test_base_setup_keeps_comments_and_other_tables(rig, tmp_path):
    """The base-set setup changes [parameters] only; the other tables' text and comments stay."""
    out = write_base_setup(rig, ("panda_joint1.x", "module.x"), tmp_path / "base.toml", comments=["base set"])
    text = out.read_text()
    assert text.startswith("# base set\n# My Panda rig: measured on 2026-12-01 with calipers.\n")
    for line in SETUP.splitlines():
        if not line.startswith(("estimate", '            "module.x"')):
            assert line in text
    assert tomllib.loads(text)["parameters"] == {"preset": "custom", "error_model": "euler",
                                                 "estimate": ["panda_joint1.x", "module.x"]}


def test_edit_setup_adds_missing_keys_and_tables():
    """A key the file lacks goes at the end of its table; a missing table at the end; dotted and inline kept."""
    text = 'a.b = 1  # dotted\n\n[t]\nx = [1, 2]  # two\n\n[u]\ny = 0\n'
    out = edit_setup(text, {("a", "b"): 2, ("t", "x"): [3.5, 4.25], ("t", "z"): "new", ("v", "w"): [1.0]},
                     drop=[("u", "y"), ("u", "missing")])
    assert out == 'a.b = 2  # dotted\n\n[t]\nx = [3.5, 4.25]  # two\nz = "new"\n\n[u]\n\n[v]\nw = [1.0]\n'


def test_calib_run_writes_the_users_setup_with_the_module_corrected(tmp_path):
    """`calib run` beside the calibrated URDF: the user's file, its comments and layout, the module's numbers
    changed to the estimate (results.json's), nothing else."""
    import json

    from typer.testing import CliRunner

    from calib.cli import app

    setup = tmp_path / "rig.toml"
    setup.write_text(SETUP)
    data, out = tmp_path / "data.csv", tmp_path / "out"
    for args in (["simulate", "--poses", "40", "--out", str(data)], ["run", "--measurements", str(data), "--out",
                                                                      str(out)]):
        result = CliRunner().invoke(app, [*args, "--urdf", str(PANDA), "--setup", str(setup)])
        assert result.exit_code == 0, result.output
    text = (out / "panda_calibrated.toml").read_text()
    body, original = _body(text), SETUP.splitlines()
    changed = [i for i, (a, b) in enumerate(zip(body, original)) if a != b]
    assert len(body) == len(original) and changed and all(original[i].startswith(("xyz", "    0.0,")) for i in changed)
    estimate = {p["name"]: p["estimate"] for p in json.loads((out / "results.json").read_text())["parameters"]}
    rig = load_rig(PANDA, setup)
    dk = np.array([estimate[name] for name in rig.parameters.names])
    M = rig.actual_placements(dk)[-1]
    written = parse_setup_text(text).module
    np.testing.assert_allclose(homogeneous(rpy_matrix(written.rpy), written.xyz), M, atol=1e-15)


GIMBAL = Path(__file__).parent / "data" / "gimbal.urdf"


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_angles_at_pitch_90_deg_are_written_near_the_files(sign):
    """The module at pitch exactly 90 deg (tests/data/gimbal.toml) and the URDF's joints at ±90 deg and 180 deg,
    their pitch changed by 0.01 rad (the beta errors): the written rpy stay within 0.05 rad of the file's, not on
    the other roll-pitch-yaw branch (roll and yaw off by π), and still give the actual rotation to 1e-12. (A turn
    about the other axes at pitch 90 deg may move roll and yaw far, in opposite senses: only their difference is
    near the file's; either branch then reproduces the rotation.)"""
    from lxml import etree

    rig = load_rig(GIMBAL, GIMBAL.with_suffix(".toml"))
    rig = rig.with_parameters(rig.parameter_set("full"))
    dk = np.where([p.name.endswith(".beta") for p in rig.parameters], sign * 0.01, 0.0)
    actual = rig.actual_placements(dk)
    written = parse_setup_text(calibrated_setup(rig, dk)).module.rpy
    assert np.abs(written - [0.0, np.pi / 2, 0.0]).max() < 0.05, written
    np.testing.assert_allclose(rpy_matrix(written), actual[-1][:3, :3], atol=1e-12)
    urdf = etree.fromstring(calibrated_urdf(rig, dk).encode())
    nominal = etree.fromstring(GIMBAL.read_bytes())
    for origin, M in zip(rig.origins[:-1], actual[:-1]):
        before = [float(v) for v in nominal.find(f"joint[@name='{origin.joint}']/origin").get("rpy").split()]
        after = np.array([float(v) for v in urdf.find(f"joint[@name='{origin.joint}']/origin").get("rpy").split()])
        assert np.abs(after - before).max() < 0.05, (origin.joint, before, after)
        np.testing.assert_allclose(rpy_matrix(after), M[:3, :3], atol=1e-12)


def test_rpy_near_reproduces_the_rotation_from_any_reference():
    from calib.model.transforms import rpy_near

    rng = np.random.default_rng(0)
    for _ in range(200):
        rpy, reference = rng.uniform(-4, 4, 3), rng.uniform(-4, 4, 3)
        near = rpy_near(rpy_matrix(rpy), reference)
        np.testing.assert_allclose(rpy_matrix(near), rpy_matrix(rpy), atol=1e-12)
        assert np.all(np.abs(near - reference) <= np.pi + 1e-12)
