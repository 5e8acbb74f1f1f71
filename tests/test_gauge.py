"""calib.analysis.gauge: the base set's model starts where its candidates' left off."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from calib.analysis.gauge import select_base
from calib.estimators.problem import Problem
from calib.measurements.mukca import read_mukca
from calib.model.bundled import mukca_panda_dir
from calib.model.rig import load_rig


@pytest.fixture(scope="module")
def mukca():
    logging.disable(logging.WARNING)  # the shipped URDF references meshes that are not shipped
    folder = mukca_panda_dir()
    rig = load_rig(folder / "mukca_panda.urdf", folder / "mukca_panda.toml")
    data = read_mukca(folder / "panda_3")
    yield rig, data.of_placements(data.placements[:2])
    logging.disable(logging.NOTSET)


def test_base_model_takes_the_candidates_nominal_kinematics(mukca):
    """After the base selection on a rig, the base set's model is made from the candidates' (their Pinocchio model)
    and gives their nominal placements and Jacobian columns, equal to a model of its own to 1e-12, without a
    kinematics pass of its own."""
    rig, data = mukca
    rig = rig.with_parameters(rig.parameters)  # a fresh rig: nothing kept from another test
    base = select_base(rig, data, problem=Problem(rig, data)).rig
    assert base.model._nominal_source is not None and base.model._nominal_source[0] is rig.model
    assert base.model.model is rig.model.model
    nominal = np.zeros(len(base.parameters))
    shared = base.model.last_placements_and_joint_jacobian(data.q, nominal)
    own = base.with_parameters(base.parameters).model.last_placements_and_joint_jacobian(data.q, nominal)
    np.testing.assert_allclose(shared[0], own[0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(shared[1], own[1], rtol=0, atol=1e-12)
