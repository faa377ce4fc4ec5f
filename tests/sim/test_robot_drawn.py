"""The arm drawn for Foxglove's 3-D panel, checked in a recorded MCAP without a screenshot:
the TF tree holds every link of the URDF hanging from ``base``, the scene one entity per
link with the URDF's visuals, and ``camera/info`` the stamps of the images. Driven as the
sim service runs (SimService over the in-memory transport, a recorder on the cell's keys)."""

from __future__ import annotations

import io
import xml.etree.ElementTree as ET
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from vision_rc.cellsetup.urdf import resolve_mesh
from vision_rc.config.launch import load_launch_file
from vision_rc.kinematics.model import RobotModel
from vision_rc.kinematics.urdf_scene import CELL_FRAMES, RobotScene
from vision_rc.services.recorder import McapRecorder
from vision_rc.services.sim import SimService
from vision_rc.wire import messages as m
from vision_rc.wire.scene import EntityKind, PrimitiveKind, Scene
from vision_rc.wire.transport import MemoryBus

DATA = Path(__file__).resolve().parents[1] / "data"


def _example_robot_data() -> Path:
    import sysconfig

    return (Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix" / "share"
            / "example-robot-data" / "robots")


UR5 = _example_robot_data() / "ur_description" / "urdf" / "ur5_robot.urdf"


def _record(launch, samples: int) -> tuple[bytes, SimService]:
    """Run the sim ``samples`` samples on home setpoints; the MCAP the recorder writes."""
    from vision_rc.sim.cell import Cell

    bus = MemoryBus()
    stream = io.BytesIO()
    rec = McapRecorder(stream, compression="zstd")
    bus.transport().subscribe_cell(lambda name, payload: rec.write(name, payload, 0))
    cfg = launch.cell_config
    with Cell(cfg, np.random.default_rng(launch.seed), mode=cfg.mode) as cell:
        sim = SimService(launch, bus.transport(), cell)
        sim.publish_start()
        hold = np.tile(cell.home, (samples, 1))
        assert sim.accept(m.SetpointChunk(0, cell.Ts_ns, hold).encode())
        sim.advance(samples)
    rec.finish()
    return stream.getvalue(), sim


def _decoded(log: bytes) -> dict[str, list]:
    out: dict[str, list] = defaultdict(list)
    for _s, channel, message in make_reader(io.BytesIO(log)).iter_messages(log_time_order=False):
        name = channel.topic.lstrip("/")
        out[name].append(m.decode(name, message.data))
    return out


@pytest.fixture(scope="module")
def recorded():
    launch = load_launch_file(DATA / "record.toml", {"sim.camera_rate_hz": 20.0})
    log, sim = _record(launch, 260)
    return launch, _decoded(log), sim


def _urdf_links(urdf: Path) -> dict[str, list[tuple[str, tuple[float, ...]]]]:
    """Each link's visuals as (kind, sizes) read straight from the URDF."""
    out: dict[str, list[tuple[str, tuple[float, ...]]]] = {}
    for link in ET.parse(urdf).getroot().findall("link"):
        shapes = []
        for visual in link.findall("visual"):
            g = next(iter(visual.find("geometry")))
            if g.tag == "box":
                shapes.append(("cube", tuple(float(v) for v in g.get("size").split())))
            elif g.tag == "cylinder":
                d = 2 * float(g.get("radius"))
                shapes.append(("cylinder", (d, d, float(g.get("length")))))
            elif g.tag == "sphere":
                d = 2 * float(g.get("radius"))
                shapes.append(("sphere", (d, d, d)))
            else:
                scale = g.get("scale")
                shapes.append(("model", tuple(float(v) for v in scale.split()) if scale
                               else (1.0, 1.0, 1.0)))
        out[str(link.get("name"))] = shapes
    return out


def _parents(transforms: list[m.Transforms]) -> dict[str, str]:
    parent: dict[str, str] = {}
    for msg in transforms:
        for tf in msg.transforms:
            assert parent.setdefault(tf.child, tf.parent) == tf.parent, \
                f"{tf.child} has two parents"
    return parent


def _reaches_base(frame: str, parent: dict[str, str]) -> bool:
    seen = set()
    while frame != "base":
        if frame in seen or frame not in parent:
            return False
        seen.add(frame)
        frame = parent[frame]
    return True


def test_every_link_of_the_urdf_is_a_tf_frame_connected_to_base(recorded):
    launch, log, _ = recorded
    links = _urdf_links(launch.cell_config.urdf)
    parent = _parents(log[m.TF])
    for link in links:
        assert link in parent, f"link {link} is not in the TF tree"
        assert _reaches_base(link, parent), f"link {link} does not hang from base"
    assert _reaches_base("marker", parent) and _reaches_base("task", parent) is False
    assert parent["base"] == "camera" and parent["camera"] == "task"


def test_the_tf_chain_from_base_to_flange_is_the_nominal_fk_of_the_reported_joints(recorded):
    _, log, sim = recorded
    states = {s.stamp_ns: s for s in log[m.ROBOT_JOINT_STATES]}
    assert len(states) >= 5
    for msg in log[m.TF][1:]:
        edges = {tf.child: tf for tf in msg.transforms}
        T, frame = np.eye(4), "flange"
        while frame != "base":
            T = edges[frame].T @ T
            frame = edges[frame].parent
        q = states[msg.stamp_ns].positions
        np.testing.assert_allclose(T, sim.cell.model.fk(q), atol=1e-9)


def test_the_scene_holds_one_entity_per_link_with_the_urdf_visuals(recorded):
    launch, log, _ = recorded
    links = _urdf_links(launch.cell_config.urdf)
    robot = [e for scene in log[m.SCENE] for e in scene.entities if e.id.startswith("robot/")]
    assert sorted(e.id for e in robot) == sorted(f"robot/{link}" for link in links)
    for e in robot:
        link = e.id.removeprefix("robot/")
        assert e.kind == EntityKind.SHAPES and e.frame_id == link
        got = sorted((p.kind.value, tuple(np.round(p.size, 9))) for p in e.primitives)
        want = sorted((k, tuple(np.round(s, 9))) for k, s in links[link])
        assert got == want, link
    assert sum(len(e.primitives) for e in robot) == sum(len(v) for v in links.values()) > 0


def test_the_via_points_and_path_are_drawn_as_before(recorded):
    _, log, _ = recorded
    first = log[m.SCENE][0]
    assert [(e.id, e.kind) for e in first.entities] == [("via/task", "spheres"),
                                                       ("path/desired", "line")]


def test_camera_info_carries_the_stamp_of_each_image(recorded):
    _, log, _ = recorded
    images = [i.stamp_ns for i in log[m.CAMERA_RGB]]
    infos = [i.stamp_ns for i in log[m.CAMERA_INFO]]
    assert len(images) >= 5 and len(set(images)) == len(images)
    assert infos == images
    assert [d.stamp_ns for d in log[m.CAMERA_DEPTH]] == images


def test_without_its_camera_the_sim_publishes_no_camera_keys_but_the_arm():
    launch = load_launch_file(DATA / "record.toml", {
        "sim.camera_rate_hz": 20.0, "sim.camera": False,
        "service": [{"name": n} for n in ("recorder", "sim", "camera", "tracker", "rc")]})
    log, _ = _record(launch, 160)
    topics = _decoded(log)
    assert not any(name.startswith("camera/") for name in topics)
    assert len(topics[m.ROBOT_JOINT_STATES]) >= 3
    assert [t.stamp_ns for t in topics[m.TF][1:]] == [
        s.stamp_ns for s in topics[m.ROBOT_JOINT_STATES]]


def test_a_ur5_is_drawn_with_its_meshes_embedded():
    model = RobotModel(UR5, "tool0")
    robot = RobotScene(model)
    assert robot.skipped == ()
    scene = Scene.decode(robot.scene().encode())
    links = _urdf_links(UR5)
    by_link = {e.id.removeprefix("robot/"): e for e in scene.entities}
    assert set(by_link) == set(links)
    meshes = 0
    root = ET.parse(UR5).getroot()
    for link in root.findall("link"):
        name = str(link.get("name"))
        files = [resolve_mesh(str(v.find("geometry/mesh").get("filename")), UR5)
                 for v in link.findall("visual")]
        models = [p for p in by_link[name].primitives if p.kind == PrimitiveKind.MODEL]
        assert [p.data for p in models] == [f.read_bytes() for f in files]
        assert all(p.media_type == "model/vnd.collada+xml" for p in models)
        meshes += len(models)
    assert meshes == 7
    # the UR5's own "base" link is not the cell's base: it is renamed, the tree stays whole
    assert by_link["base"].frame_id == "urdf/base"
    tfs = robot.transforms(np.zeros(model.nq))
    parent = {tf.child: tf.parent for tf in tfs}
    assert len(parent) == len(tfs)  # one parent each
    assert all(_reaches_base(robot.frame_of[link], parent) for link in links)
    assert _reaches_base("flange", parent) and not set(parent) & (set(CELL_FRAMES) - {"flange"})


def test_every_tf_message_holds_the_cell_edges_and_one_per_joint(recorded):
    _, log, _ = recorded
    counts = Counter(len(t.transforms) for t in log[m.TF])
    assert set(counts) == {3 + 8}  # task, camera, marker edges + base->root + 7 joints


def test_the_recorded_scene_of_point_sets_encodes_to_the_same_bytes_as_before():
    with open(DATA / "cell_n12.mcap", "rb") as f:
        recorded = [message.data for _s, _c, message in
                    make_reader(f).iter_messages(topics=["/scene"])]
    assert recorded
    for data in recorded:
        assert Scene.decode(data).encode() == data


def test_every_primitive_kind_survives_the_wire_with_its_pose_size_and_colour():
    from vision_rc.wire.scene import Primitive, SceneEntity

    pose = np.eye(4)
    pose[:3, 3] = (0.1, -0.2, 0.3)
    pose[:3, :3] = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    prims = (Primitive(PrimitiveKind.CUBE, pose, np.array([0.1, 0.2, 0.3]), (1, 0, 0, 1)),
             Primitive(PrimitiveKind.SPHERE, pose, np.full(3, 0.05), (0, 1, 0, 1)),
             Primitive(PrimitiveKind.CYLINDER, pose, np.array([0.1, 0.1, 0.4]), (0, 0, 1, 1)),
             Primitive(PrimitiveKind.MODEL, pose, np.ones(3), (0.5, 0.5, 0.5, 1),
                       data=b"solid x\nendsolid x\n", media_type="model/stl",
                       override_color=True))
    ent = Scene(7, (SceneEntity("robot/l", "l", EntityKind.SHAPES, np.zeros((0, 3)), prims),))
    (back,) = Scene.decode(ent.encode()).entities
    assert back.kind == EntityKind.SHAPES and back.frame_id == "l"
    for want, got in zip(prims, back.primitives, strict=True):
        assert got.kind == want.kind and got.color == tuple(float(c) for c in want.color)
        np.testing.assert_allclose(got.pose, want.pose, atol=1e-12)
        np.testing.assert_allclose(got.size, want.size)
        assert (got.data, got.media_type, got.override_color) == (
            want.data, want.media_type, want.override_color)
