"""Several measurement sets in one calibration: setup parsing, the stacked observation, per-set σ."""

from __future__ import annotations

import numpy as np
import pytest

from calib.errors import SetupError
from calib.measurements.kinds import points
from calib.measurements.simulation import sample_poses, simulate
from calib.measurements.stack import SetsData, build_stack
from calib.model.bundled import mybot_urdf
from calib.model.noise import NoiseModel
from calib.model.setup_file import parse_setup_text
from calib.model.transforms import rpy_matrix
from calib.model.urdf import load_robot
from fd import assert_jacobian_matches_fd

RIG = """
[module]
frame = "laser_module"
lasers = ["l1", "l2", "l3"]

[screen]
center = [0.3, -0.2]
size = [3.0, 3.0]

[parameters]
preset = "paper"
"""
TWO_SETS = RIG + """
[measurement.laser]
kind = "spots"

[measurement.tracker]
kind = "points"
markers = { m1 = "laser_module" }
offsets = { m1 = [0.0, 0.0, 0.05] }
sigma = 0.0001
"""
TRACKER = np.eye(4)
TRACKER[:3, :3] = rpy_matrix(np.array([0.1, -0.2, 0.3]))
TRACKER[:3, 3] = [0.5, -0.3, 0.2]
OFFSET = np.array([[0.002, -0.001, 0.052]])


def two_set_data(stack, n: int, rng: np.random.Generator, spot_sigma: float = 0.0, point_sigma: float = 0.0,
                 dk: np.ndarray | None = None):
    """True errors (``dk``, or random within 10 mm / 1 deg) and a spots set and a points set on other poses."""
    if dk is None:
        dk = rng.uniform(-1, 1, len(stack.parameters)) * stack.parameters.scale(0.010, np.deg2rad(1.0))
    split = stack.split(dk)
    noise = NoiseModel("gauss", spot_sigma) if spot_sigma else NoiseModel("none")
    spots = simulate(stack.rigs["laser"], n, rng, errors=split["laser"], noise=noise).measurements
    q = sample_poses(stack.rigs["laser"], n, rng)  # any pose the arm takes: the tracker sees the module
    marker = points.simulate(stack.rigs["tracker"], q, split["tracker"], TRACKER, OFFSET, rng, sigma=point_sigma)
    return dk, SetsData({"laser": spots, "tracker": marker})


@pytest.fixture(scope="module")
def stack():
    return build_stack(load_robot(mybot_urdf()), parse_setup_text(TWO_SETS))


def test_named_sets_parse_in_file_order_and_share_the_rest():
    """[measurement.NAME] tables give named sets of their own kinds; each set's setup keeps its own keys only."""
    setup = parse_setup_text(TWO_SETS)
    assert setup.set_names == ("laser", "tracker")
    assert [s.kind for s in setup.sets.values()] == ["spots", "points"]
    tracker = setup.for_set("tracker")
    assert tracker.measurement.link == "laser_module" and tracker.module is None and tracker.screen is None
    assert tracker.measurement.link_key == "measurement.tracker.markers"
    assert setup.for_set("laser").screen is not None and setup.preset == "paper"


def test_a_single_measurement_table_is_one_set_named_after_its_kind():
    """A plain [measurement] stays valid: one set, named after its kind (spots when the table is absent)."""
    assert parse_setup_text(RIG).set_names == ("spots",)
    one = parse_setup_text('[measurement]\nkind = "points"\nmarkers = { m1 = "tool0" }\n')
    assert one.set_names == ("points",) and one.for_set("points").measurement.kind == "points"


@pytest.mark.parametrize("text, key, words", [
    (RIG + '[measurement.truth]\nkind = "spots"\n', "measurement.truth", "reserved"),
    (RIG + '[measurement.2nd]\nkind = "spots"\n', "measurement.2nd", "start with a letter"),
    (RIG + '[measurement.laser]\nsigma = 1\n', "measurement.laser.kind", "missing"),
    (RIG + '[measurement]\nkind = "spots"\n[measurement.tracker]\nkind = "points"\nmarkers = { m = "l1" }\n',
     "measurement.tracker", "also has keys"),
    ('[measurement.tracker]\nkind = "points"\nmarkers = { m = "l1" }\n[measurement.laser]\nkind = "spots"\n',
     "module", "[measurement.laser] is laser spots"),
    ('[module]\nframe = "laser_module"\nlasers = ["l1"]\n[measurement.a]\nkind = "points"\nmarkers = { m = "l1" }\n',
     "module", "only goes with the laser-spot"),
    (RIG + '[measurement.laser]\nkind = "spots"\n[measurement.tracker]\nkind = "points"\nmarkers = "l1"\n',
     "measurement.tracker.markers", "must be a table"),
    (RIG + '[measurement.tracker]\nkind = "points"\nmarkers = { m = "l1" }\ntool_link = "l2"\n',
     "measurement.tracker.tool_link", "names the measured link twice"),
    ('[parameters]\npreset = "auto"\n[measurement.a]\nkind = "points"\nmarkers = { m = "l1" }\n'
     '[measurement.b]\nkind = "points"\nmarkers = { m = "l2" }\n', "parameters.preset", "auto"),
    ('[parameters]\nelasticity = ["j2"]\n[measurement.a]\nkind = "points"\nmarkers = { m = "l1" }\n'
     '[measurement.b]\nkind = "points"\nmarkers = { m = "l2" }\n', "parameters.elasticity", "not supported"),
])
def test_bad_sets_name_the_key(text, key, words):
    """A bad set name, a reserved one, a set without kind, mixed forms, spots without [module]: the key is named."""
    with pytest.raises(SetupError) as e:
        parse_setup_text(text)
    assert e.value.key == key and words in str(e.value)


def test_a_set_declared_twice_is_a_toml_error_with_its_line():
    """Two [measurement.NAME] tables of one name: refused as TOML, with the line."""
    with pytest.raises(SetupError) as e:
        parse_setup_text(RIG + '[measurement.a]\nkind = "spots"\n[measurement.a]\nkind = "spots"\n')
    assert e.value.line is not None and "not valid TOML" in str(e.value)


def test_stack_is_the_union_of_the_sets_parameters(stack):
    """Each set has its rig; dk is the union of their selections, each set's columns found by name."""
    assert stack.names == ("laser", "tracker")
    for name, rig in stack.rigs.items():
        assert tuple(stack.parameters.names[i] for i in stack.columns(name)) == rig.parameters.names
    other = build_stack(load_robot(mybot_urdf()), parse_setup_text(TWO_SETS.replace(
        'markers = { m1 = "laser_module" }', 'markers = { m1 = "link6" }').replace("m1 = [0.0, 0.0, 0.05]",
                                                                                 "m1 = [0.0, 0.0, 0.0]")))
    tracker = other.rigs["tracker"]
    assert tracker.origins[-1].joint == "tool" and "lm.x" not in tracker.parameters.names
    assert set(other.parameters.names) == set().union(*(r.parameters.names for r in other.rigs.values()))


def test_stacked_jacobian_matches_finite_differences(stack):
    """The stacked J (robot columns scattered by name, nuisance per set, rows whitened) is -de/dx."""
    rng = np.random.default_rng(3)
    _, data = two_set_data(stack, 4, rng, 0.001, 0.0001)
    obs = stack.observe(data, {"laser": 0.001, "tracker": 0.0002})
    assert obs.nuisance.names[0] == "tracker.tracker.x" and obs.n_data == 4 * 6 + 4 * 3
    x = np.concatenate([rng.normal(0, 1e-3, len(stack.parameters)), obs.nuisance.initial + rng.normal(0, 1e-3, 9)])
    assert_jacobian_matches_fd(obs, x, len(stack.parameters))
    e, _ = obs.evaluate(x[: len(stack.parameters)], x[len(stack.parameters):])
    raw = obs.set_residuals(x[: len(stack.parameters)], x[len(stack.parameters):])
    np.testing.assert_allclose(e[obs.rows["laser"]], raw["laser"] / 0.001)
    np.testing.assert_allclose(e[obs.rows["tracker"]], raw["tracker"] / 0.0002)


def test_spots_and_tracker_share_no_gauge(stack):
    """Spots see the base (the screen is known): nothing is gauge; two tracker sets share the base gauge."""
    from calib.analysis.gauge import gauge_names

    assert gauge_names(stack) == ()
    twin = TWO_SETS.replace('[measurement.laser]\nkind = "spots"\n', '[measurement.other]\nkind = "points"\n'
                            'markers = { m2 = "link5" }\n').replace(RIG, "")
    both = build_stack(load_robot(mybot_urdf()), parse_setup_text(twin))
    assert set(gauge_names(both)) == set(gauge_names(both.rigs["other"])) & set(gauge_names(both.rigs["tracker"]))
    assert gauge_names(both)


def test_noise_free_two_sets_fit_exactly(stack):
    """Noise-free spots and tracker data: the fused fit reproduces the true frames at fresh poses to 1e-9 m at the
    setup's prior (σ at its floor: the prior weighs 1e-6 of its weight), and to 1e-8 m with the prior's scale from
    the data (the default: λ ≈ 0.6, a pull three times the setup prior's, 1.7e-9 m measured)."""
    from calib.analysis.frame_error import frame_error
    from calib.runs.kinds import KindRunOptions
    from calib.runs.run import calibrate

    rng = np.random.default_rng(1)
    dk, data = two_set_data(stack, 20, rng)
    default = calibrate(stack, data).calibration
    run = calibrate(stack, data, KindRunOptions(prior_scale="setup"))
    cal = run.calibration
    assert cal.converged and {s.source for s in cal.sigmas.values()} == {"floor"}
    fresh = sample_poses(stack.rigs["laser"], 30, np.random.default_rng(9))
    estimate = dict(zip(cal.rig.parameters.names, cal.result.dk))
    rig = stack.rigs["laser"]
    dk_est = np.array([estimate.get(n, 0.0) for n in rig.parameters.names])
    assert frame_error(rig, fresh, dk_est, stack.split(dk)["laser"]) < 1e-9
    estimate = dict(zip(default.rig.parameters.names, default.result.dk))
    assert default.prior_scale.rule == "evidence" and {s.source for s in default.sigmas.values()} == {"floor"}
    assert frame_error(rig, fresh, np.array([estimate.get(n, 0.0) for n in rig.parameters.names]),
                       stack.split(dk)["laser"]) < 1e-8
    nu = dict(zip(cal.observation.nuisance.names, cal.result.nuisance_estimate))
    np.testing.assert_allclose([nu[f"tracker.marker.m1.{a}"] for a in "xyz"], OFFSET[0], atol=1e-9)
    rows = {(r.set, r.model): r.figures["rms_mm"] for r in run.sets["tracker"].figures}
    assert rows[("calibration", "calibrated")] < 1e-6 < rows[("calibration", "registration only")]


def test_each_set_gets_its_own_sigma(stack):
    """Variance components: with 1 mm spots and 0.05 mm tracker noise, each set's σ comes from its own residuals."""
    from calib.runs.fit import KindRunOptions, fit_stack

    rng = np.random.default_rng(5)
    _, data = two_set_data(stack, 40, rng, 0.001, 0.00005)
    cal = fit_stack(stack, data)
    assert cal.sigmas["laser"].source == cal.sigmas["tracker"].source == "evidence"
    assert cal.sigmas["laser"].value == pytest.approx(0.001, rel=0.2)
    assert cal.sigmas["tracker"].value == pytest.approx(0.00005, rel=0.25)
    dof = sum(s.dof for s in cal.sigmas.values())
    assert data_rows(data) - len(cal.result.estimate) - 2 <= dof <= data_rows(data) - cal.selection.rank
    fixed = fit_stack(stack, data, KindRunOptions(fixed_sigma=True))
    assert {n: s.value for n, s in fixed.sigmas.items()} == {"laser": pytest.approx(0.002 / np.sqrt(3)),
                                                             "tracker": 0.0001}
    assert {s.source for s in fixed.sigmas.values()} == {"setup"}


def data_rows(data: SetsData) -> int:
    return sum(d.q.shape[0] * (6 if hasattr(d, "spots") else 3) for d in data.sets.values())


def test_a_sets_kind_keys_are_checked_with_its_table_named():
    """A bad key of a named set's kind is refused when the rigs are built, the key named in the set's table."""
    bad = TWO_SETS.replace("sigma = 0.0001", "sigma = -1.0")
    with pytest.raises(SetupError) as e:
        build_stack(load_robot(mybot_urdf()), parse_setup_text(bad))
    assert e.value.key == "measurement.tracker.sigma" and "'measurement.tracker.sigma'" in str(e.value)


@pytest.mark.parametrize("sets, key, words", [
    ('[measurement.laser]\nkind = "spots"\n[measurement.tracker]\nkind = "points"\n', "measurement.tracker.markers",
     "is missing or not a link name; kind = \"points\" needs it"),
    ('[measurement.laser]\nkind = "spots"\n[measurement.tracker]\nkind = "sockets"\ntool_link = "l1"\n',
     "measurement.tracker.point_link", "(not 'measurement.tracker.tool_link')"),
    ('[measurement.laser]\nkind = "spots"\npoint_link = "l1"\n[measurement.tracker]\nkind = "points"\n'
     'markers = { m = "l1" }\n', "measurement.laser.point_link", "measured with the laser module"),
])
def test_a_set_whose_chain_ends_elsewhere_than_its_kind_says_is_refused(sets, key, words):
    """Each kind says which key names its measured link (its CHAIN_END): a set naming another, or none, is refused
    when the rigs are built, the kind's key named."""
    text = RIG + sets if "point_link" not in sets else sets
    with pytest.raises(SetupError) as e:
        build_stack(load_robot(mybot_urdf()), parse_setup_text(text))
    assert e.value.key == key and words in str(e.value)


def test_a_custom_selection_the_sets_cannot_determine_is_refused_before_the_fit():
    """Two tracker sets and a custom selection with the last joint's rotation (a marker's offset repeats it):
    refused with the parameter named, before any fit."""
    from calib.errors import IdentifiabilityError
    from calib.runs.fit import fit_stack

    text = ('[parameters]\npreset = "custom"\nestimate = ["j2.x", "j3.x", "j7.theta", "lm.x"]\n'
            '[measurement.a]\nkind = "points"\nmarkers = { m1 = "laser_module" }\n'
            '[measurement.b]\nkind = "points"\nmarkers = { m2 = "laser_module" }\n')
    stack = build_stack(load_robot(mybot_urdf()), parse_setup_text(text))
    rng = np.random.default_rng(2)
    q = [points.sample_poses(stack.rigs["a"], 12, rng) for _ in range(2)]
    data = SetsData({name: points.simulate(rig, qi, np.zeros(len(rig.parameters)), TRACKER, OFFSET, rng)
                     for (name, rig), qi in zip(stack.rigs.items(), q)})
    with pytest.raises(IdentifiabilityError) as e:
        fit_stack(stack, data)
    assert e.value.key == "parameters.estimate" and ("lm.x" in str(e.value) or "j7.theta" in str(e.value))



@pytest.mark.parametrize("parameters, spots, others", [
    ("", "euler", "euler"),  # no preset: MyBot's spots "paper"; with a points set the kinds' pair (full, euler)
    ('[parameters]\nkeep_nominal = ["j1.x"]\n', "euler", "euler"),
    ('[parameters]\npreset = "full"\n', "local", "euler"),  # a kind other than spots keeps its Euler model
    ('[parameters]\npreset = "full"\nerror_model = "local"\n', "local", "local"),
    ('[parameters]\npreset = "paper"\n', "euler", "euler"),
])
def test_the_error_model_follows_the_kinds_for_one_set_and_several(parameters, spots, others):
    """The rule of docs/setup.md (`error_model` row): a setup whose sets are all spots, one or several, selects in
    the preset's model; one with a set of another kind, one set or several, in the Euler model unless the file says
    otherwise. The stack and every set's rig agree."""
    rig = RIG.replace('[parameters]\npreset = "paper"\n', "")
    laser = '[measurement.laser]\nkind = "spots"\n'
    tracker = "[measurement.tracker]" + TWO_SETS.split("[measurement.tracker]")[1]
    cases = {"laser": (rig + parameters + laser, spots),
             "laser+laser2": (rig + parameters + laser + laser.replace("laser]", "laser2]"), spots),
             "tracker": (parameters + tracker, others), "laser+tracker": (rig + parameters + laser + tracker, others)}
    robot = load_robot(mybot_urdf())
    for name, (text, model) in cases.items():
        stack = build_stack(robot, parse_setup_text(text))
        assert stack.parameters.error_model == model, name
        assert {r.parameters.error_model for r in stack.rigs.values()} == {model}, name
