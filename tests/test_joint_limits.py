"""Joint values past the URDF limits: within ``measurement.limit_tolerance`` kept with one warning, beyond refused.

On FIGAROH's TIAGo recording (tests/data/figaroh_tiago, Apache-2.0), whose torso height exceeds the URDF's
0.35 m limit by 0.18 mm once.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest

from calib.errors import MeasurementFileError, SetupError
from calib.measurements.kinds import read_data
from calib.model.rig import load_rig
from calib.model.setup_file import parse_setup_text

DATA = Path(__file__).parent / "data" / "figaroh_tiago"
URDF = DATA / "tiago_48_schunk.urdf"
SETUP = (DATA / "tiago.toml").read_text()


def _rig(extra: str = ""):
    text = SETUP.replace('kind = "points"', f'kind = "points"\n{extra}')
    return load_rig(URDF, parse_setup_text(text, DATA / "tiago.toml"))


def test_value_within_tolerance_is_kept_with_one_warning(caplog):
    """The 0.350181 m torso height loads as recorded; one warning names the joint and the excess in mm."""
    with caplog.at_level(logging.WARNING, logger="calib"):
        data = read_data(DATA / "tiago_train_bl.csv", _rig())
    column = data.joint_names.index("torso_lift_joint")
    assert np.isclose(data.q[:, column].max(), 0.35018063257809234, rtol=0, atol=1e-15)
    warnings = [r.getMessage() for r in caplog.records if "limit_tolerance" in r.getMessage()]
    assert len(warnings) == 1
    assert "1 joint value past" in warnings[0] and "torso_lift_joint by 0.181 mm" in warnings[0]


def test_value_beyond_tolerance_is_refused():
    """With limit_tolerance = 0.0001 (0.1 mm) the same file is refused, naming its line and column."""
    with pytest.raises(MeasurementFileError) as info:
        read_data(DATA / "tiago_train_bl.csv", _rig("limit_tolerance = 0.0001"))
    message = str(info.value)
    assert "torso_lift_joint" in message and "limit_tolerance = 0.0001" in message and ":5" in message


@pytest.mark.parametrize("value", ["-0.001", "0.5", '"1mm"', "true"])
def test_bad_tolerance_names_the_key(value):
    """A negative, huge or non-numeric tolerance is refused naming measurement.limit_tolerance."""
    with pytest.raises(SetupError, match="measurement.limit_tolerance"):
        _rig(f"limit_tolerance = {value}")


def test_spots_setups_take_the_key():
    """The laser-spot kind accepts the key too (its [measurement] table takes no other)."""
    setup = parse_setup_text('[measurement]\nlimit_tolerance = 0.002\n[module]\nframe = "m"\nlasers = ["l1"]\n'
                             '[screen]\ncenter = [0, 0]\nsize = [1, 1]\n')
    assert setup.measurement.limit_tolerance == 0.002
