"""The calibrated model of a ``results.json`` written by ``calib run``, for the viewer."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from calib.errors import InputError, SetupError
from calib.measurements.kinds.geometry import KindGeometry
from calib.model.parameters import ERROR_MODELS
from calib.model.rig import Rig, default_setup_path, load_rig


def results_calibration(path: str | Path, rig: Rig) -> tuple[Rig, np.ndarray]:
    """The calibrated model of a ``results.json`` written by ``calib run``.

    The model is rebuilt from what the file says: its parameter names select
    the parameters (the results may use another selection than the setup's
    preset), and ``parameter_selection.error_model`` (``"euler"`` or
    ``"local"``) says how they compose with the nominal origins. A file
    without it (a kind's results) is read in the rig's own error model.

    Args:
        path: The results file: ``{"parameters": [{"name": "<joint>.<kind>",
            "estimate": <SI value>, ...}, ...], ...}``.
        rig: The nominal rig.

    Returns:
        The rig with the file's parameter selection, and its (p,) dk [m, rad].

    Raises:
        InputError: the file is missing, is not JSON, has no ``parameters``
            list, names a parameter that is not on the chain, or names an
            unknown error model.
    """
    path = Path(path)
    entries = _parameter_entries(path)
    error_model = _error_model(path, rig)
    values: dict[str, float] = {}
    for i, entry in enumerate(entries):
        if not isinstance(entry, dict) or not isinstance(entry.get("name"), str):
            raise InputError(f"entry {i} of 'parameters' has no name.", path=path, key=f"parameters[{i}]")
        estimate = entry.get("estimate")
        if isinstance(estimate, bool) or not isinstance(estimate, (int, float)) or not np.isfinite(estimate):
            raise InputError(f"parameter '{entry['name']}' has no finite estimate.", path=path,
                             key=f"parameters[{i}].estimate")
        values[entry["name"]] = float(estimate)
    try:
        selected = rig.with_parameters(rig.parameter_set("custom", tuple(values), error_model))
    except SetupError as e:
        raise InputError(f"the results do not fit this robot: {e.message}", path=path, key="parameters",
                         hint="Give the URDF and setup the results were computed with.") from e
    return selected, selected.parameters.vector(values)


def _error_model(path: Path, rig: Rig) -> str:
    """The error model the results were estimated in: ``parameter_selection.error_model``, else the rig's."""
    selection = _document(path).get("parameter_selection")
    model = selection.get("error_model") if isinstance(selection, dict) else None
    if model is None:
        return rig.parameters.error_model
    if model not in ERROR_MODELS:
        raise InputError(f"unknown error model {model!r}; expected one of {', '.join(ERROR_MODELS)}.", path=path,
                         key="parameter_selection.error_model", hint="Use the results.json that `calib run` wrote.")
    return model


def results_set_geometries(path: str | Path, names: tuple[str, ...]) -> dict[str, KindGeometry]:
    """``{set name: estimated geometry}`` of a ``results.json`` of several measurement sets (``sets.NAME.geometry``)
    for the sets ``names`` that have one.

    Raises:
        InputError: the file cannot be read, or a set's ``geometry`` is malformed.
    """
    doc = _document(Path(path))
    sets = doc.get("sets") if isinstance(doc, dict) else None
    out = {}
    for name in names:
        entry = sets.get(name) if isinstance(sets, dict) else None
        if not isinstance(entry, dict) or entry.get("geometry") is None:
            continue
        try:
            out[name] = KindGeometry.from_dict(entry["geometry"])
        except (KeyError, TypeError, ValueError, AttributeError) as e:
            raise InputError(f"malformed 'sets.{name}.geometry': {e}.", path=path, key=f"sets.{name}.geometry",
                             hint="Use the results.json that `calib run` wrote.") from None
    return out


def results_geometry(path: str | Path) -> KindGeometry | None:
    """The estimated nuisance geometry of a kind's ``results.json`` (key ``geometry``), or None without one.

    Raises:
        InputError: the file cannot be read, or its ``geometry`` is malformed.
    """
    path = Path(path)
    doc = _document(path)
    if not isinstance(doc, dict) or "geometry" not in doc:
        return None
    try:
        return KindGeometry.from_dict(doc["geometry"])
    except (KeyError, TypeError, ValueError, AttributeError) as e:
        raise InputError(f"malformed 'geometry': {e}.", path=path, key="geometry",
                         hint="Use the results.json that `calib run` wrote.") from e


def _document(path: Path):
    if not path.is_file():
        raise InputError("the results file does not exist.", path=path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as e:
        raise InputError(f"not valid JSON: {e.msg}.", path=path, line=e.lineno, column=e.colno) from e
    except UnicodeDecodeError as e:
        raise InputError("the results file is not UTF-8 text.", path=path) from e
    return doc


def _parameter_entries(path: Path) -> list:
    doc = _document(path)
    entries = doc.get("parameters") if isinstance(doc, dict) else None
    if not isinstance(entries, list) or not entries:
        raise InputError("no 'parameters' list: this is not a results file of `calib run`.", path=path,
                         key="parameters", hint='Expected {"parameters": [{"name": ..., "estimate": ...}, ...]}.')
    return entries


def load_calibration(rig: Rig, *, results: str | Path | None = None, calibrated_urdf: str | Path | None = None,
                     setup: str | Path | None = None) -> tuple[Rig, np.ndarray | None, Rig | None]:
    """The calibration to show, from a results file or a calibrated URDF (at most one).

    Args:
        rig: The nominal rig.
        results: A ``results.json`` of ``calib run``.
        calibrated_urdf: A calibrated URDF; its setup is the ``.toml`` beside
            it when there is one (``calib run`` writes one when the setup
            places the module), else ``setup``, else the nominal rig's setup.
        setup: The setup to use with ``calibrated_urdf`` when none is beside it.

    Returns:
        ``(rig, dk, calibrated)`` for :func:`~calib.viz.scene.build_scene`: the
        rig to predict with (with the results' parameter selection), its dk or
        None, and the calibrated URDF's rig or None.

    Raises:
        InputError: both sources are given, or either cannot be used.
    """
    if results is not None and calibrated_urdf is not None:
        raise InputError("give either --results or --calibrated-urdf, not both.", key="--results")
    if results is not None:
        selected, dk = results_calibration(results, rig)
        return selected, dk, None
    if calibrated_urdf is not None:
        beside = default_setup_path(calibrated_urdf)
        cal_setup = beside if beside.is_file() else (setup if setup is not None else rig.setup.path)
        return rig, None, load_rig(calibrated_urdf, cal_setup)
    return rig, None, None
