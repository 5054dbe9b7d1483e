"""Throughput of the auvlog MCAP writer/reader vs the bare ``mcap`` library, same run.

Writer: messages/s of :class:`auvlog.mcaplog.McapLog` for the per-step message mix of a
SIL pair (protobuf serialisation included) vs ``mcap.writer.Writer.add_message`` fed with
pre-serialised bytes (no serialisation at all), and the ratio.
Reader: :func:`auvlog.mcaplog.read_run` (to pandas) vs bare ``mcap`` iteration + protobuf
decode of the same files, and the ratio.

Usage: ``python bench/bench_logging.py [--steps N] [--repeat R]``. Prints, does not assert.
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from google.protobuf.message import Message
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from auvlog import channels
from auvlog.mcaplog import McapLog, file_descriptor_set, read_run
from auvlog.proto import auvlog_pb2 as pb

DT_S = 0.1


def step_messages(k: int) -> list[tuple[str, Message, float]]:
    """The messages of one lockstep step: (topic, message, t_sim_s)."""
    t = k * DT_S
    w = 1_700_000_000_000_000_000 + k * 1000
    psi = math.remainder(0.01 * k, 2 * math.pi)
    pose = PoseInFrame(frame_id="ned")
    pose.timestamp.FromNanoseconds(round(t * 1e9))
    pose.pose.position.x = 1.5 * t
    pose.pose.position.y = 0.1 * t
    pose.pose.orientation.z = math.sin(psi / 2)
    pose.pose.orientation.w = math.cos(psi / 2)
    pkt = bytes(range(40))
    return [
        ("/plant/state", pb.PlantState(t_sim_s=t, wall_time_ns=w, step=k, v_mps=0.01, r_radps=0.02,
                                       psi_rad=psi, x_m=1.5 * t, y_m=0.1 * t, rudder_rad=0.05,
                                       rudder_cmd_rad=0.06, u0_mps=1.5), t),
        ("/plant/pose", pose, t),
        ("/plant/mavlink", pb.MavlinkPacket(t_sim_s=t, wall_time_ns=w, direction=1, data=pkt,
                                            peer="127.0.0.1:14551", accepted=True), t),
        ("/plant/mavlink", pb.MavlinkPacket(t_sim_s=t, wall_time_ns=w, direction=2, data=pkt[:30],
                                            peer="127.0.0.1:14551", accepted=True), t),
        ("/controller/input", pb.ControllerInput(t_sim_s=t, wall_time_ns=w, step=k, psi_rad=psi,
                                                 r_radps=0.02, v_mps=0.01, x_m=1.5 * t,
                                                 y_m=0.1 * t), t),
        ("/controller/estimate", pb.Estimate(t_sim_s=t, wall_time_ns=w, v_hat_mps=0.01,
                                             r_hat_radps=0.02, psi_hat_rad=psi,
                                             psi_err_rad=1e-4), t),
        ("/controller/command", pb.RudderCommand(t_sim_s=t, wall_time_ns=w, step=k,
                                                 nominal_rad=0.04, switching_rad=0.02,
                                                 total_rad=0.06, applied_rad=0.06, sigma=0.1,
                                                 psi_ref_rad=psi, psi_ref_rate_radps=0.0), t),
        ("/controller/guidance", pb.Guidance(t_sim_s=t, wall_time_ns=w, wp_index=1, mode=2,
                                             xte_m=0.5, along_track_m=100.0, wp_dist_m=101.0,
                                             psi_cmd_rad=psi, psi_track_rad=psi, sigma=0.1), t),
        ("/controller/mavlink", pb.MavlinkPacket(t_sim_s=t, wall_time_ns=w, direction=1,
                                                 data=pkt[:30], peer="127.0.0.1:14550",
                                                 accepted=True), t),
        ("/controller/mavlink", pb.MavlinkPacket(t_sim_s=t, wall_time_ns=w, direction=2, data=pkt,
                                                 peer="127.0.0.1:14550", accepted=True), t),
    ]


def _best(fn: Callable[[], float], repeat: int) -> float:
    return min(fn() for _ in range(repeat))


def bench_auvlog(msgs: list[tuple[str, Message, float]], out: Path) -> float:
    """Seconds to write ``msgs`` with McapLog (plant and controller files)."""
    epoch = 1_700_000_000_000_000_000
    t0 = time.perf_counter()
    with McapLog(out / "plant.mcap", epoch) as plant, \
            McapLog(out / "controller.mcap", epoch) as ctrl:
        pw, cw = plant.write, ctrl.write
        for topic, m, t in msgs:
            if topic.startswith("/plant/"):
                pw(topic, m, t)
            else:
                cw(topic, m, t)
    return time.perf_counter() - t0


def bench_bare(msgs: list[tuple[str, Message, float]], out: Path) -> float:
    """Seconds for bare ``mcap`` Writer.add_message with pre-serialised bytes."""
    epoch = 1_700_000_000_000_000_000
    pre = [(topic, m.SerializeToString(), epoch + round(t * 1e9)) for topic, m, t in msgs]
    t0 = time.perf_counter()
    writers = {}
    ids: dict[str, tuple[Writer, int]] = {}
    for side in ("plant", "controller"):
        f = open(out / f"bare_{side}.mcap", "wb")  # noqa: SIM115
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(profile="auvlog")
        writers[side] = (w, f)
    for spec in channels.CHANNELS.values():
        w = writers[spec.writer][0]
        sid = w.register_schema(spec.schema_name, "protobuf",
                                file_descriptor_set(spec.message_class))
        ids[spec.topic] = (w, w.register_channel(spec.topic, "protobuf", sid))
    for topic, data, lt in pre:
        w, cid = ids[topic]
        w.add_message(cid, lt, data, lt)
    for w, f in writers.values():
        w.finish()
        f.close()
    return time.perf_counter() - t0


def bench_read_bare(run: Path) -> float:
    """Seconds for bare mcap iteration + protobuf FromString of both files."""
    classes = channels.message_classes()
    t0 = time.perf_counter()
    for name in ("plant.mcap", "controller.mcap"):
        with open(run / name, "rb") as f:
            for schema, _ch, msg in make_reader(f).iter_messages():
                classes[schema.name].FromString(msg.data)
    return time.perf_counter() - t0


def bench_read_run(run: Path) -> float:
    """Seconds for read_run to DataFrames."""
    t0 = time.perf_counter()
    read_run(run)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20_000, help="lockstep steps (10 msgs each)")
    ap.add_argument("--repeat", type=int, default=3, help="best of R runs")
    args = ap.parse_args()
    msgs = [m for k in range(args.steps) for m in step_messages(k)]
    n = len(msgs)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        t_ours = _best(lambda: bench_auvlog(msgs, out), args.repeat)
        t_bare = _best(lambda: bench_bare(msgs, out), args.repeat)
        size = sum((out / f).stat().st_size for f in ("plant.mcap", "controller.mcap"))
        print(f"messages per run: {n} ({args.steps} steps x {n // args.steps} msgs), "
              f"files {size / 1e6:.1f} MB")
        print(f"write  auvlog McapLog (incl. serialise): {n / t_ours:12,.0f} msg/s")
        print(f"write  bare mcap Writer (pre-serialised): {n / t_bare:12,.0f} msg/s")
        print(f"write  ratio auvlog/bare: {t_bare / t_ours:.2f}x faster")
        t_rr = _best(lambda: bench_read_run(out), args.repeat)
        t_rb = _best(lambda: bench_read_bare(out), args.repeat)
        print(f"read   auvlog read_run -> pandas:        {n / t_rr:12,.0f} msg/s")
        print(f"read   bare mcap iterate + FromString:   {n / t_rb:12,.0f} msg/s")
        print(f"read   ratio read_run/bare time: {t_rr / t_rb:.2f} (target <= 1.5)")


if __name__ == "__main__":
    main()
