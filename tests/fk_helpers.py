"""Plain Pinocchio forward kinematics of a URDF file, for checks that a written URDF is the robot it claims."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin


def frame_id(model: pin.Model, name: str) -> int:
    """The frame ``name`` of ``model``; where a link and its joint share the name (the Z1), the link's body frame."""
    try:
        fid = model.getFrameId(name)
    except ValueError:
        fid = model.getFrameId(name, pin.FrameType.BODY)
    assert fid < model.nframes, name
    return fid


def placements(urdf: Path, frame: str, q: np.ndarray, names, base: str | None = None) -> np.ndarray:
    """(n, 4, 4) the placement of ``frame`` in the world (or in ``base``) by plain Pinocchio FK of ``urdf`` at ``q``
    (n, len(names)) of the joints ``names``, the others at their neutral value."""
    model = pin.buildModelFromUrdf(str(urdf))
    data = model.createData()
    fid = frame_id(model, frame)
    bid = None if base is None else frame_id(model, base)
    index = [model.joints[model.getJointId(name)].idx_q for name in names]
    out = []
    for qi in q:
        full = pin.neutral(model)
        full[index] = qi
        pin.framesForwardKinematics(model, data, full)
        M = data.oMf[fid] if bid is None else data.oMf[bid].inverse() * data.oMf[fid]
        out.append(M.homogeneous)
    return np.array(out)
