"""The setups calib writes are the user's files with new values: comments, key order and layout kept."""

from __future__ import annotations

import re

import numpy as np
import pytest
import tomllib

from calib.analysis.base_parameters import write_base_setup
from calib.model.bundled import example_robot_data_dir
from calib.model.rig import load_rig
from calib.model.setup_file import parse_setup_text
from calib.model.setup_text import edit_setup
from calib.model.transforms import homogeneous, rpy_matrix
from calib.model.urdf_writer import calibrated_setup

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
