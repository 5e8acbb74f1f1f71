"""`calib import rosbag`: bags written with rosbags itself (sqlite3 and mcap), known postures, noise and clock
offsets, read back into measurement files of the setup's kind; bad bags exit 2 naming the bag and the topic."""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from calib.cli import app
from calib.measurements.kinds import read_data
from calib.measurements.rosbag import BagError, ImportSpec, StillOptions, import_bag
from calib.measurements.rosbag.clock import AmbiguousOffset, estimate_offset
from calib.measurements.rosbag.simulate import TF_CHILD, TOPICS, BagScenario, tool_measure, write_bag
from calib.measurements.rosbag.still import Window, still_windows
from calib.model.bundled import example_robot_data_dir, mukca_panda_dir, robots_dir
from calib.model.rig import load_rig
from calib.model.transforms import xyz_rpy_matrix

UR10 = example_robot_data_dir() / "ur_description/urdf/ur10_robot.urdf"
POINTS_SETUP = robots_dir() / "ur10_points" / "ur10_points.toml"
TRACKER = xyz_rpy_matrix([2.0, 0.5, -0.3], [0.3, -0.2, 2.0])
MARKER = xyz_rpy_matrix([0.03, -0.02, 0.08], [0.1, 0.2, 0.3])
SMALL = dict(move=1.5, hold=2.5)
"""Short bags for the tests: 4 s per posture."""


@pytest.fixture(scope="module")
def rig():
    return load_rig(UR10, POINTS_SETUP)


def _postures(rig, n: int, seed: int = 0) -> np.ndarray:
    lo, hi = rig.sampling_ranges.T
    return np.random.default_rng(seed).uniform(lo, hi, (n, len(lo)))


def _bag(tmp_path, rig, q, name="bag", seed=1, **scenario):
    """Write a bag of postures ``q`` seen by the tracker; return its path and the noise-free poses at ``q``."""
    measure = tool_measure(rig, np.zeros(len(rig.parameters)), TRACKER, MARKER)
    path = tmp_path / (f"{name}.bag" if scenario.get("storage") == "ros1" else name)  # ROS 1: one .bag file
    write_bag(path, rig.joint_names, q, measure, BagScenario(**{**SMALL, **scenario}), np.random.default_rng(seed))
    return path, measure(q)


def _spec(message="point", **kw) -> ImportSpec:
    topic = TOPICS[message][0]
    child = TF_CHILD if message == "tf" else None
    return ImportSpec("/joint_states", points=((topic, child, "m1"),), **kw)


def test_still_windows_are_trimmed_and_short_runs_dropped():
    """Runs of still samples become windows trimmed at both ends; a run shorter than `time` is dropped."""
    t = np.arange(0, 10, 0.01)
    still = ((t > 1) & (t < 3)) | ((t > 5) & (t < 5.8))
    found = still_windows(t, still, StillOptions(time=1.0, trim=0.25))
    assert len(found.kept) == 1 and len(found.short) == 1
    assert found.kept[0].start == pytest.approx(1.26) and found.kept[0].end == pytest.approx(2.74)


def test_still_windows_split_at_a_gap():
    """A gap in the stream (dropped messages) ends a window: a hold is only seen where there are samples."""
    t = np.r_[np.arange(0, 3, 0.01), np.arange(4, 7, 0.01)]
    found = still_windows(t, np.ones(len(t), dtype=bool), StillOptions(time=1.0, trim=0.25))
    assert [(round(w.start, 2), round(w.end, 2)) for w in found.kept] == [(0.25, 2.74), (4.25, 6.74)]


def _pattern(offset: float, n: int = 10, period: float = 5.0, hold: float = 3.0, jitter: float = 0.0):
    rng = np.random.default_rng(0)
    starts = np.arange(n) * period + rng.uniform(-jitter, jitter, n)
    joints = tuple(Window(s, s + hold) for s in starts)
    stream = tuple(Window(s + offset + 0.03, s + offset + hold - 0.05) for s in starts)
    return joints, stream


@pytest.mark.parametrize("offset", [0.0, 0.7, -1.9, 2.3])
def test_offset_from_the_window_pattern(offset):
    """The clock offset comes back to 20 ms from still windows alone, for offsets up to half a posture."""
    found = estimate_offset(*_pattern(offset))
    assert abs(found.seconds - offset) < 0.02 and found.agreeing == 10 and found.limit == pytest.approx(2.5)


@pytest.mark.parametrize("offset", [2.7, 5.7, -6.3])
def test_offset_beyond_half_a_posture_is_refused(offset):
    """An offset over half the spacing between postures is refused, never paired one posture off."""
    with pytest.raises(AmbiguousOffset) as err:
        estimate_offset(*_pattern(offset))
    assert err.value.limit == pytest.approx(2.5)


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
@pytest.mark.parametrize("message", ["point", "pose", "transform", "tf"])
def test_round_trip_points(tmp_path, rig, storage, message):
    """8 postures, 0.1 mm noise, 0.7 s clock offset: all found, joints to 1e-4 rad, the marker to 0.1 mm,
    the offset to 10 ms, in both storage formats and from every message type (/tf with its child frame)."""
    q = _postures(rig, 8)
    path, truth = _bag(tmp_path, rig, q, storage=storage, message=message)
    result = import_bag(path, rig, _spec(message))
    got = read_data_text(tmp_path, rig, result.csv)
    assert len(got) == 8
    assert np.abs(got.q - q).max() < 1e-4
    assert np.linalg.norm(got.points[:, 0] - truth[:, :3], axis=1).max() < 1e-4
    (offset,) = result.pairing.offsets.values()
    assert abs(offset.seconds - 0.7) < 0.01 and not offset.given


@pytest.mark.parametrize("message", ["point", "transform"])
def test_round_trip_ros1_bag(tmp_path, rig, message):
    """A ROS 1 .bag file (rosbags' rosbag1 writer, ROS 1 serialization: the batch decoder stands aside) gives the
    same postures."""
    q = _postures(rig, 6, seed=8)
    path, truth = _bag(tmp_path, rig, q, storage="ros1", message=message)
    got = read_data_text(tmp_path, rig, import_bag(path, rig, _spec(message)).csv)
    assert len(got) == 6 and np.abs(got.q - q).max() < 1e-4
    assert np.linalg.norm(got.points[:, 0] - truth[:, :3], axis=1).max() < 1e-4


def read_data_text(tmp_path, rig, text):
    path = tmp_path / "imported.csv"
    path.write_text(text)
    return read_data(path, rig)


def test_round_trip_poses(tmp_path):
    """--poses from a TransformStamped topic gives the poses kind's file: quaternions averaged to the true one."""
    rig = load_rig(UR10, robots_dir().parent / "tests" / "data" / "ur10_poses.toml")
    q = _postures(rig, 6)
    path, truth = _bag(tmp_path, rig, q, message="transform")
    result = import_bag(path, rig, ImportSpec("/joint_states", poses=(TOPICS["transform"][0], None)))
    got = read_data_text(tmp_path, rig, result.csv)
    assert np.abs(got.q - q).max() < 1e-4
    assert np.linalg.norm(got.poses[:, :3, 3] - truth[:, :3], axis=1).max() < 1e-4
    quats = np.array([np.r_[r[3:]] for r in truth])
    import pinocchio as pin
    for M, qt in zip(got.poses, quats):
        assert np.linalg.norm(pin.log3(M[:3, :3] @ pin.Quaternion(qt).toRotationMatrix().T)) < 1e-9


@pytest.mark.parametrize("offset", [-1.6, 1.9])
def test_streams_seconds_apart_pair_correctly(tmp_path, rig, offset):
    """Clocks seconds apart (below half of the 4 s between postures): every posture is paired with its own."""
    q = _postures(rig, 6, seed=3)
    path, truth = _bag(tmp_path, rig, q, clock_offset=offset)
    result = import_bag(path, rig, _spec())
    got = read_data_text(tmp_path, rig, result.csv)
    assert len(got) == 6 and np.linalg.norm(got.points[:, 0] - truth[:, :3], axis=1).max() < 1e-4
    assert abs(next(iter(result.pairing.offsets.values())).seconds - offset) < 0.01


def test_offset_larger_than_a_posture_is_refused_and_can_be_given(tmp_path, rig):
    """A 5.3 s offset (more than the 4 s posture) is refused naming the topics; given with --clock-offset,
    every posture pairs with its own."""
    q = _postures(rig, 6, seed=4)
    path, truth = _bag(tmp_path, rig, q, clock_offset=5.3)
    with pytest.raises(BagError) as err:
        import_bag(path, rig, _spec())
    assert "/joint_states" in str(err.value) and "/tracker/point" in str(err.value) and "--clock-offset" in str(err.value)
    result = import_bag(path, rig, _spec(clock_offset=5.3))
    got = read_data_text(tmp_path, rig, result.csv)
    assert len(got) == 6 and np.linalg.norm(got.points[:, 0] - truth[:, :3], axis=1).max() < 1e-4


def test_moving_marker_and_short_holds_are_dropped_with_reasons(tmp_path, rig):
    """Of 7 postures, one held 1 s (too short) and one whose marker sways while the joints stand still:
    the other 5 are kept, each with its own joints, and the report gives both reasons."""
    q = _postures(rig, 7, seed=5)
    holds = (2.5, 2.5, 1.0, 2.5, 2.5, 2.5, 2.5)
    path, truth = _bag(tmp_path, rig, q, holds=holds, moving_marker=(4,))
    result = import_bag(path, rig, _spec())
    got = read_data_text(tmp_path, rig, result.csv)
    keep = [0, 1, 3, 5, 6]
    assert len(got) == 5 and np.abs(got.q - q[keep]).max() < 1e-4
    assert np.linalg.norm(got.points[:, 0] - truth[keep, :3], axis=1).max() < 1e-4
    joints = [d.reason for d in result.pairing.dropped if d.stream == "/joint_states"]
    assert "too short" in joints and "moving /tracker/point" in joints


def test_sockets_from_labels(tmp_path):
    """Two std_msgs/String topics give the sockets kind's placement and socket columns, each posture the label
    published before it; the joints come from JointState messages that also carry the gripper."""
    folder = mukca_panda_dir()
    rig = load_rig(folder / "mukca_panda.urdf", folder / "mukca_panda.toml")
    q = _postures(rig, 8, seed=6)
    placements = ("front", "front", "front", "front", "back", "back", "back", "back")
    sockets = ("0", "0", "1", "1", "0", "0", "1", "1")
    measure = tool_measure(rig, np.zeros(len(rig.parameters)), np.eye(4), np.eye(4))
    write_bag(tmp_path / "bag", rig.joint_names, q, measure, BagScenario(**SMALL, storage="mcap"),
              np.random.default_rng(0), labels={"/placement": placements, "/socket": sockets})
    spec = ImportSpec("/joint_states", labels=(("/placement", "placement"), ("/socket", "socket")))
    got = read_data_text(tmp_path, rig, import_bag(tmp_path / "bag", rig, spec).csv)
    assert tuple(got.placement) == placements and tuple(got.socket) == sockets
    assert np.abs(got.q - q).max() < 1e-4


def test_images_and_poses_csv_for_calib_spots(tmp_path, mybot):
    """--images writes one image per posture, the one seen while the robot holds it, and a poses.csv that
    `calib spots` reads."""
    from calib.images.poses import read_pose_images

    q = _postures(mybot, 5, seed=7)

    def view(qi):  # a bright square whose place follows the first joint
        img = np.full((48, 64), 30, dtype=np.uint8)
        x = int(np.clip(32 + 8 * qi[0], 4, 56))
        img[20:28, x - 4:x + 4] = 220
        return img

    measure = tool_measure(mybot, np.zeros(len(mybot.parameters)), np.eye(4), np.eye(4))
    write_bag(tmp_path / "bag", mybot.joint_names, q, measure,
              BagScenario(**SMALL, image_rate=15.0, storage="sqlite3"), np.random.default_rng(0), image=view)
    result = CliRunner().invoke(app, ["import", "rosbag", str(tmp_path / "bag"), "--joints", "/joint_states",
                                      "--images", "/camera/image_raw", "--images-out", str(tmp_path / "img")])
    assert result.exit_code == 0, result.output
    import cv2
    poses = read_pose_images(tmp_path / "img", mybot.joint_names, mybot.frame_names)
    assert len(poses) == 5 and np.abs(poses.q - q).max() < 1e-4
    for qi, (name,) in zip(q, poses.images):
        assert np.array_equal(cv2.imread(str(tmp_path / "img" / name), cv2.IMREAD_GRAYSCALE), view(qi))


class _Run:
    """A CLI result with its output unwrapped (the error console wraps long lines)."""

    def __init__(self, result) -> None:
        self.exit_code, self.output = result.exit_code, " ".join(result.output.split())


def _cli(*args):
    return _Run(CliRunner().invoke(app, ["import", "rosbag", *map(str, args)]))


def _points_cli(bag, out, *extra):
    return _cli(bag, "--joints", "/joint_states", "--urdf", UR10, "--setup", POINTS_SETUP, "--out", out, *extra)


def test_cli_writes_the_file_and_prints_the_report(tmp_path, rig):
    """The command writes a points file `calib run` reads, prints the clock offset and the postures kept,
    and writes the report with one line per posture."""
    path, _ = _bag(tmp_path, rig, _postures(rig, 6), storage="mcap")
    out, report = tmp_path / "m.csv", tmp_path / "report.txt"
    result = _points_cli(path, out, "--points", "/tracker/point:m1", "--report", report)
    assert result.exit_code == 0, result.output
    assert "clock offset: /tracker/point = /joint_states +0.70" in result.output
    assert "postures kept: 6" in result.output
    assert len(read_data(out, rig)) == 6 and report.read_text().count("joint spread") == 7


@pytest.mark.parametrize("args, says", [
    (("--points", "/nope:m1"), "topic /nope: no such topic"),
    (("--points", "/joint_states:m1"), "topic /joint_states: its messages are sensor_msgs/msg/JointState"),
    (("--points", "/tf:m1"), "topic /tf: no such topic"),
    (("--points", "/tracker/point:m2"), "valid measurement file for the setup's kind 'points': unknown column 'm2_x'"),
    (("--points", "/tracker/point"), "TOPIC:MARKER"),
])
def test_bad_topics_exit_2(tmp_path, rig, args, says):
    """An unknown topic, a topic of the wrong type, a marker the setup does not know: exit 2 naming the bag."""
    path, _ = _bag(tmp_path, rig, _postures(rig, 4))
    out = tmp_path / "m.csv"
    result = _points_cli(path, out, *args)
    assert result.exit_code == 2, result.output
    assert says in result.output and (str(path) in result.output or "TOPIC:MARKER" in says)
    assert not out.exists()


def test_missing_chain_joints_are_named(tmp_path, rig):
    """JointState messages without some chain joints: exit 2 naming the missing joints; joints not in the
    chain (the gripper) are ignored."""
    q = _postures(rig, 4)
    measure = tool_measure(rig, np.zeros(len(rig.parameters)), TRACKER, MARKER)
    names = rig.joint_names[:4]
    write_bag(tmp_path / "bag", names, q[:, :4], lambda x: measure(np.c_[x, np.zeros((len(x), 2))]),
              BagScenario(**SMALL), np.random.default_rng(0))
    result = _points_cli(tmp_path / "bag", tmp_path / "m.csv", "--points", "/tracker/point:m1")
    assert result.exit_code == 2
    assert "missing wrist_2_joint, wrist_3_joint" in result.output and "/joint_states" in result.output


def test_empty_and_corrupted_bags_exit_2(tmp_path, rig):
    """An empty bag, a bag whose database is damaged, and a path that is no bag: exit 2 naming the bag."""
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    empty = tmp_path / "empty"
    with Writer(empty, version=9) as w:
        w.add_connection("/joint_states", "sensor_msgs/msg/JointState", typestore=get_typestore(Stores.ROS2_HUMBLE))
    result = _points_cli(empty, tmp_path / "m.csv", "--points", "/tracker/point:m1")
    assert result.exit_code == 2 and "holds no message" in result.output and str(empty) in result.output

    for storage in ("sqlite3", "mcap"):
        path, _ = _bag(tmp_path, rig, _postures(rig, 4), name=f"bad_{storage}", storage=storage)
        data = next(p for p in path.iterdir() if p.suffix in (".db3", ".mcap"))
        raw = bytearray(data.read_bytes())
        raw[len(raw) // 3: len(raw) // 3 + 4096] = b"\xff" * 4096
        data.write_bytes(bytes(raw))
        result = _points_cli(path, tmp_path / "m.csv", "--points", "/tracker/point:m1")
        assert result.exit_code == 2, (storage, result.output)
        assert str(path) in result.output and "Traceback" not in result.output

    result = _points_cli(tmp_path / "nothing", tmp_path / "m.csv", "--points", "/tracker/point:m1")
    assert result.exit_code == 2 and "no such bag" in result.output


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_fast_cdr_path_equals_rosbags(tmp_path, storage, monkeypatch):
    """The batch CDR decoder gives bit for bit what rosbags' deserializer gives: JointState messages from two
    publishers (the arm in any order, the gripper alone), PointStamped with two frame names, PoseStamped and
    TransformStamped."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    from calib.measurements.rosbag import bag as bag_module
    from calib.measurements.rosbag.bag import Request, read_streams

    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    rng = np.random.default_rng(0)
    chain = ("a", "b", "c")

    def header(k, frame):
        return T["std_msgs/msg/Header"](T["builtin_interfaces/msg/Time"](1000 + k // 10, (k % 10) * 10 ** 8 + 7), frame)

    path = tmp_path / "bag"
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3) as w:
        cons = {t: w.add_connection(t, m, typestore=ts) for t, m in (
            ("/joint_states", "sensor_msgs/msg/JointState"), ("/p", "geometry_msgs/msg/PointStamped"),
            ("/pose", "geometry_msgs/msg/PoseStamped"), ("/tf1", "geometry_msgs/msg/TransformStamped"))}
        for k in range(200):
            stamp = 10 ** 9 * 1000 + k * 10 ** 8
            names = ["c", "a", "b"] if k % 3 else ["gripper"]
            js = T["sensor_msgs/msg/JointState"](header(k, ""), names, rng.normal(size=len(names)),
                                                 rng.normal(size=len(names)) if k % 2 else np.zeros(0), np.zeros(0))
            p = T["geometry_msgs/msg/Point"](*rng.normal(size=3))
            o = T["geometry_msgs/msg/Quaternion"](*rng.normal(size=4))
            msgs = {"/joint_states": js,
                    "/p": T["geometry_msgs/msg/PointStamped"](header(k, "tracker" if k % 5 else "tr"), p),
                    "/pose": T["geometry_msgs/msg/PoseStamped"](header(k, "w"), T["geometry_msgs/msg/Pose"](p, o)),
                    "/tf1": T["geometry_msgs/msg/TransformStamped"](header(k, "w"), "m1", T["geometry_msgs/msg/Transform"](
                        T["geometry_msgs/msg/Vector3"](1.0, 2.0, float(k)), o))}
            for topic, msg in msgs.items():
                w.write(cons[topic], stamp + k, ts.serialize_cdr(msg, cons[topic].msgtype))
    requests = (Request("/joint_states", "joints"), Request("/p", "points"), Request("/pose", "poses"),
                Request("/tf1", "points"), Request("/tf1", "poses"))
    decoded, real = [], bag_module.cdr.decode

    def spy(msgtype, raws):
        out = real(msgtype, raws)
        decoded.append(int(out[0].sum()))
        return out

    monkeypatch.setattr(bag_module.cdr, "decode", spy)
    fast = read_streams(path, requests, chain)
    assert sum(decoded) == 800  # every message of the four topics took the fast path
    monkeypatch.setattr(bag_module.cdr, "DECODED", ())
    slow = read_streams(path, requests, chain)
    for a, b in zip(fast, slow):
        for field in ("t", "received", "values", "index"):
            assert np.array_equal(getattr(a, field), getattr(b, field)), (a.request, field)
        assert a.frame == b.frame and a.skipped == b.skipped
    assert len(fast[0].t) == 133 and fast[0].skipped == {"without every joint of the chain": 67}


def test_two_markers_from_tf_child_frames(tmp_path, rig):
    """Two --points on /tf, one per child frame, fill a two-marker setup's columns, each from its own transforms."""
    setup = tmp_path / "two.toml"
    setup.write_text(POINTS_SETUP.read_text().replace('markers = { m1 = "tool0" }', 'markers = { m1 = "tool0", m2 = "tool0" }'))
    two = load_rig(UR10, setup)
    q = _postures(two, 5, seed=9)
    path, truth = _bag(tmp_path, two, q, message="tf")
    spec = ImportSpec("/joint_states", points=(("/tf", TF_CHILD, "m1"), ("/tf", "other_marker", "m2")))
    result = import_bag(path, two, spec)
    got = read_data_text(tmp_path, two, result.csv)
    assert got.points.shape == (5, 2, 3)
    for k in range(2):  # the simulator's other_marker carries the same transform as marker_1
        assert np.linalg.norm(got.points[:, k] - truth[:, :3], axis=1).max() < 1e-4
    assert set(result.pairing.offsets) == {f"/tf:{TF_CHILD}", "/tf:other_marker"}


def test_image_messages_raw_and_compressed():
    """A CompressedImage is written as the bytes it holds; an rgb8 Image is written as PNG with its colours in
    OpenCV's BGR order; both give the same thumbnail as the mono8 image of the same grey scene."""
    import cv2
    from rosbags.typesys import Stores, get_typestore

    from calib.measurements.rosbag.images import image_file, pixels, thumbnail

    T = get_typestore(Stores.ROS2_HUMBLE).types
    header = T["std_msgs/msg/Header"](T["builtin_interfaces/msg/Time"](0, 0), "camera")
    grey = np.random.default_rng(0).integers(0, 255, (30, 40), dtype=np.uint8)
    mono = T["sensor_msgs/msg/Image"](header, 30, 40, "mono8", 0, 40, grey.ravel())
    rgb = T["sensor_msgs/msg/Image"](header, 30, 40, "rgb8", 0, 120, np.repeat(grey[..., None], 3, axis=2).ravel())
    png = cv2.imencode(".png", grey)[1].tobytes()
    compressed = T["sensor_msgs/msg/CompressedImage"](header, "png", np.frombuffer(png, dtype=np.uint8))
    assert image_file(compressed) == (".png", png)
    colour = np.zeros((2, 2, 3), dtype=np.uint8)
    colour[..., 0] = 200  # red in rgb8
    red = T["sensor_msgs/msg/Image"](header, 2, 2, "rgb8", 0, 6, colour.ravel())
    assert pixels(red)[0, 0].tolist() == [0, 0, 200]
    ext, data = image_file(mono)
    assert ext == ".png" and np.array_equal(cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED), grey)
    assert np.allclose(thumbnail(mono), thumbnail(rgb), atol=2 / 255) and np.allclose(thumbnail(mono),
                                                                                        thumbnail(compressed))


def test_cli_defaults_are_the_library_defaults():
    """The command's threshold defaults are those of StillOptions and ImportSpec (written twice so that
    `calib --help` loads no numpy)."""
    import inspect

    from calib.cli.importers import rosbag

    params = inspect.signature(rosbag).parameters
    d, spec = StillOptions(), ImportSpec("/j")
    pairs = {"still_speed": d.speed, "still_time": d.time, "trim": d.trim, "still_window": d.window,
             "still_image": spec.image_speed, "stamps": spec.stamps}
    assert {k: params[k].default.default for k in pairs} == pairs


def test_a_wrong_given_offset_pairs_nothing(tmp_path, rig):
    """--clock-offset 2.0 on a bag whose clocks differ by 0.7 s: the windows no longer overlap long enough, so
    no posture is paired (exit 2, the reasons named, no file), rather than a posture paired with a move."""
    path, _ = _bag(tmp_path, rig, _postures(rig, 4))
    out = tmp_path / "m.csv"
    result = _points_cli(path, out, "--points", "/tracker/point:m1", "--clock-offset", "2.0")
    assert result.exit_code == 2 and "no static posture found" in result.output
    assert "too short once paired" in result.output and not out.exists()
