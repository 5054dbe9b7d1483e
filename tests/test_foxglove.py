"""Every run opens in Foxglove's panels as it is: read with the python ``mcap`` reader and
protobuf classes built from the files' own schemas (not our reader, not the foxglove
package), each Foxglove channel decodes, the frames chain map -> ned -> base_link onto
the true pose, the fix is the default origin's, the scene holds the mission, and
docs/foxglove-layout.json names only channels a run has."""

from __future__ import annotations

import json
import math
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "examples" / "two-waypoints.toml"
FOXGLOVE = {"/plant/pose": "foxglove.PoseInFrame", "/plant/location": "foxglove.LocationFix",
            "/plant/tf": "foxglove.FrameTransforms", "/plant/events": "foxglove.Log",
            "/controller/scene": "foxglove.SceneUpdate", "/controller/events": "foxglove.Log"}


def _read(path: Path) -> tuple[dict[str, str], dict[str, list[tuple[int, object]]]]:
    """(topic -> schema name, topic -> [(log_time ns, decoded message)]) of one file."""
    classes: dict[int, type] = {}
    schemas: dict[str, str] = {}
    out: dict[str, list[tuple[int, object]]] = defaultdict(list)
    with path.open("rb") as f:
        for schema, channel, msg in make_reader(f).iter_messages():
            if schema.encoding != "protobuf":
                continue
            if schema.id not in classes:
                pool = descriptor_pool.DescriptorPool()
                fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
                for fd in fds.file:
                    pool.Add(fd)
                classes[schema.id] = message_factory.GetMessageClass(
                    pool.FindMessageTypeByName(schema.name))
            schemas[channel.topic] = schema.name
            out[channel.topic].append((msg.log_time, classes[schema.id].FromString(msg.data)))
    return schemas, out


@pytest.fixture(scope="module")
def run(sil_run):
    run_dir = sil_run(str(SCENARIO))
    schemas, msgs = {}, {}
    for name in ("plant.mcap", "controller.mcap"):
        s, m = _read(run_dir / name)
        schemas.update(s)
        msgs.update(m)
    return run_dir, schemas, msgs


def _ns(ts) -> int:
    return ts.seconds * 1_000_000_000 + ts.nanos


def _rot(q) -> np.ndarray:
    x, y, z, w = q.x, q.y, q.z, q.w
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def test_each_foxglove_channel_decodes_with_sim_time_stamps(run) -> None:
    _, schemas, msgs = run
    assert {t: schemas.get(t) for t in FOXGLOVE} == FOXGLOVE
    for topic in FOXGLOVE:
        assert msgs[topic], topic
        for log_time, m in msgs[topic]:
            stamp = m.timestamp if hasattr(m, "timestamp") else (
                m.transforms[0].timestamp if topic == "/plant/tf" else m.entities[0].timestamp)
            # Log.timestamp too: the files carry sim time (run_epoch + t_sim), not wall time
            assert _ns(stamp) == log_time, topic
    states = msgs["/plant/state"]
    assert len(msgs["/plant/pose"]) == len(msgs["/plant/tf"]) == len(msgs["/plant/location"])
    assert len(msgs["/plant/pose"]) == math.ceil(len(states) / 2)  # 10 Hz of a 20 Hz plant


def test_transforms_chain_map_ned_base_link_onto_the_true_pose(run) -> None:
    _, _, msgs = run
    state = {t: m for t, m in msgs["/plant/state"]}
    for log_time, tfs in msgs["/plant/tf"][::10]:
        by_child = {tf.child_frame_id: tf for tf in tfs.transforms}
        assert {c: tf.parent_frame_id for c, tf in by_child.items()} == {
            "ned": "map", "base_link": "ned"}
        s = state[log_time]
        m2n, n2b = by_child["ned"], by_child["base_link"]
        r_map_ned, r_ned_body = _rot(m2n.rotation), _rot(n2b.rotation)
        origin = r_map_ned @ np.array([n2b.translation.x, n2b.translation.y,
                                       n2b.translation.z])
        forward = r_map_ned @ r_ned_body @ np.array([1.0, 0.0, 0.0])
        down = r_map_ned @ np.array([0.0, 0.0, 1.0])
        # map is z up with x east, y north: the vehicle at (east, north, 0), heading
        # psi from north towards east, and NED's z (down) pointing down
        np.testing.assert_allclose(origin, [s.y_m, s.x_m, 0.0], atol=1e-9)
        np.testing.assert_allclose(forward, [math.sin(s.psi_rad), math.cos(s.psi_rad), 0.0],
                                   atol=1e-9)
        np.testing.assert_allclose(down, [0.0, 0.0, -1.0], atol=1e-12)


def test_location_fix_from_the_default_origin(run) -> None:
    _, _, msgs = run
    state = {t: m for t, m in msgs["/plant/state"]}
    t, fix = msgs["/plant/location"][-1]
    s = state[t]
    # WGS 84 at 36.6 N: 1 deg of latitude is 110.970 km, of longitude 89.476 km
    assert fix.latitude == pytest.approx(36.6 + s.x_m / 110_970.16, abs=1e-9)
    assert fix.longitude == pytest.approx(-121.9 + s.y_m / 89_475.76, abs=1e-9)
    assert s.x_m > 30.0  # the vehicle went somewhere (the last waypoint is 40 m north)


def test_scene_has_the_mission_and_each_active_waypoint(run) -> None:
    _, _, msgs = run
    (_, mission), = msgs["/controller/mission"]
    wps = [(w.x_m, w.y_m, w.watch_radius_m) for w in mission.waypoints]
    scene = msgs["/controller/scene"]
    first = scene[0][1].entities[0]
    assert first.id == "mission" and first.frame_id == "ned"
    path = [ln for ln in first.lines if ln.type == 0]  # LINE_STRIP
    circles = [ln for ln in first.lines if ln.type == 1]  # LINE_LOOP
    assert len(path) == 1 and [(p.x, p.y) for p in path[0].points] == [w[:2] for w in wps]
    assert [(s.pose.position.x, s.pose.position.y) for s in first.spheres] == [w[:2] for w in wps]
    for c, (x, y, r) in zip(circles, wps, strict=True):
        d = [math.hypot(p.x - x, p.y - y) for p in c.points]
        assert min(d) == pytest.approx(r) and max(d) == pytest.approx(r)
    active = [m.entities[0] for _, m in scene[1:]]
    targets = []
    for _, g in msgs["/controller/guidance"]:
        if not targets or targets[-1] != g.wp_index:
            targets.append(g.wp_index)
    assert [e.id for e in active] == ["active_waypoint"] * len(targets)
    assert [(e.spheres[0].pose.position.x, e.spheres[0].pose.position.y) for e in active] == [
        wps[k][:2] for k in targets]


def test_layout_opens_the_panels_on_channels_a_run_has(run) -> None:
    _, schemas, _ = run
    layout = json.loads((ROOT / "docs" / "foxglove-layout.json").read_text())
    panels = {k.split("!")[0] for k in layout["configById"]}
    assert panels == {"3D", "map", "Plot", "RosOut", "RawMessages"}
    used = set()
    for cfg in layout["configById"].values():
        used |= {p["value"].split(".")[0] for p in cfg.get("paths", [])}
        used |= set(cfg.get("topics", {})) | {cfg[k] for k in ("topicPath", "followTopic")
                                             if k in cfg}
    assert used and used <= set(schemas), used - set(schemas)
    assert layout["configById"]["3D!auvlog3d"]["transforms"]["frame"] == "map"
