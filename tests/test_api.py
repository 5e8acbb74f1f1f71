"""The public API: what `calib` exports, that importing it stays cheap, and that `calibrate` checks its arguments."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import calib
from calib.errors import InputError
from calib.estimators import EKFOptions, GaussNewtonOptions, LMOptions, OnlineOptions, Prior, calibrate
from calib.measurements.simulation import simulate

INIT = Path(calib.__file__)


def test_every_exported_name_resolves():
    """Each name of __all__ loads as the very object of the module it is documented in (a function or class of
    that name, or a constant), and the analysis, pose-selection and run entry points are among them."""
    import importlib

    from calib import _EXPORTS

    for name in calib.__all__:
        value = getattr(calib, name)
        assert value is getattr(importlib.import_module(_EXPORTS[name]), name), name
        if callable(value) and hasattr(value, "__qualname__"):
            assert value.__qualname__ == name, (name, value.__qualname__)
        else:
            assert isinstance(value, (tuple, str, frozenset, dict)), (name, type(value))
    for name in ("analyze", "select_poses", "check_identifiable", "StudyRun", "Run", "paper_study",
                 "calibrate_kind", "calibration_outputs"):
        assert name in calib.__all__
    assert "example_robot_data_dir" not in calib.__all__  # a test helper, not API
    with pytest.raises(AttributeError):
        calib.no_such_name  # noqa: B018


def test_type_checkers_see_every_exported_name():
    """The TYPE_CHECKING block imports exactly the names of __all__, each from the module __getattr__ loads it from."""
    tree = ast.parse(INIT.read_text())
    block = next(n for n in tree.body if isinstance(n, ast.If) and getattr(n.test, "id", "") == "TYPE_CHECKING")
    seen = {a.name: node.module for node in block.body if isinstance(node, ast.ImportFrom) for a in node.names}
    assert sorted(seen) == calib.__all__
    from calib import _EXPORTS

    assert seen == _EXPORTS


def test_import_calib_is_cheap():
    """`import calib` imports no URDF writer, plotting or viewer library (checked in a fresh interpreter)."""
    code = ("import sys, calib; heavy = [m for m in ('yourdfpy', 'trimesh', 'matplotlib', 'meshcat', 'pinocchio') "
            "if m in sys.modules]; print(heavy)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout


@pytest.fixture(scope="module")
def data(mybot):
    return simulate(mybot, 20, np.random.default_rng(0), errors="paper").measurements


@pytest.mark.parametrize("method, options, expected", [
    ("ekf", LMOptions(), "EKFOptions"),
    ("lm", EKFOptions(), "LMOptions"),
    ("lse", OnlineOptions(), "GaussNewtonOptions"),
    ("online-ekf", GaussNewtonOptions(), "OnlineOptions"),
])
def test_options_of_another_method_are_refused(mybot, data, method, options, expected):
    """Options that belong to another method raise InputError naming the class to pass (and the method they fit)."""
    with pytest.raises(InputError) as err:
        calibrate(mybot, data, method, options=options)
    assert expected in str(err.value) and err.value.key == "options"
    assert "method=" in str(err.value)


def test_unknown_method_lists_the_methods(mybot, data):
    """An unknown method raises InputError listing every method, with a suggestion for a near miss."""
    with pytest.raises(InputError) as err:
        calibrate(mybot, data, "ekf2")
    text = str(err.value)
    assert err.value.key == "method" and "Did you mean 'ekf'" in text
    assert all(f"'{m}'" in text for m in ("lm", "lse", "ekf", "online-ekf"))


def test_arguments_that_do_not_apply_are_refused(mybot, data):
    """A prior with the EKF (whose P0 is its prior), a prior without sigma, and an unknown loss raise InputError."""
    with pytest.raises(InputError, match="P0"):
        calibrate(mybot, data, "ekf", prior=Prior.from_spec(mybot), sigma=0.001)
    with pytest.raises(InputError, match="sigma"):
        calibrate(mybot, data, "lm", prior=Prior.from_spec(mybot))
    with pytest.raises(InputError, match="huber"):
        LMOptions(loss="tukey")
    with pytest.raises(InputError, match="literal"):
        EKFOptions(form="woodbury")


def test_matching_options_run(mybot, data):
    """The right options class for each batch method is accepted and used."""
    r = calibrate(mybot, data, "ekf", options=EKFOptions(max_iterations=3))
    assert r.method == "ekf" and r.iterations == 3
    assert calibrate(mybot, data, "lse", options=GaussNewtonOptions(max_iterations=2)).iterations <= 2
