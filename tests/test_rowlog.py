"""Logging off the step (issue 31 item 2): rows queued by the loop and encoded when their
chunk closes (auvlog.mcaplog.rows.RowLog) make the same file as the per-step path.

The reference is the per-step path as it was: each step's messages built and written
with ``McapLog.write_many`` at once. The chunked path queues the same values as rows,
filled into reused message objects at chunk close. Both files are read with the
independent ``mcap`` library and compared message by message (topic, log time, publish
time, sequence, bytes), in file order and through time-window queries that select chunks
by their recorded times. Real files, no mocks.
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import random
import signal
import subprocess
import sys
import textwrap
import time
import warnings
from pathlib import Path

import pytest
import zstandard
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from mcap.exceptions import EndOfFile
from mcap.reader import make_reader
from mcap.records import Chunk
from mcap.records import Message as McapMessage
from mcap.stream_reader import StreamReader

from auvlog.mcaplog import McapLog, McapRecoveryWarning, read_file
from auvlog.mcaplog.rows import RowLog
from auvlog.proto import auvlog_pb2 as pb

ROOT = Path(__file__).resolve().parents[1]
EPOCH = 1_765_000_000_123_456_789
DT_S = 0.01
#: 2.37 s of sim time at 0.5 s a chunk: four whole chunks and a partial last one.
STEPS = 237
STATE = ("t_sim_s", "wall_time_ns", "step", "v_mps", "r_radps", "psi_rad", "x_m", "y_m",
         "rudder_rad", "rudder_cmd_rad", "u0_mps")
PACKET = ("t_sim_s", "direction", "data", "wall_time_ns", "peer", "accepted")


def _steps(n: int) -> list[dict]:
    """n steps of values a plant logs, with the doubles whose encoding is tricky (zero is
    omitted on the wire, -0.0 and NaN are not) and a datagram or two per step."""
    rng = random.Random(31)
    tricky = [0.0, -0.0, float("nan"), 1e-300, -math.pi]
    out = []
    for k in range(n):
        t = k * DT_S
        vals = [rng.choice(tricky) if rng.random() < 0.1 else rng.uniform(-3, 3)
                for _ in range(8)]
        state = (t, EPOCH + 7_000 * k + rng.randrange(1000), k, *vals)
        dgs = [((t - DT_S) if d == 2 else t, d, rng.randbytes(rng.randrange(20, 60)),
                EPOCH + 7_000 * k + d, "127.0.0.1:14551", rng.random() > 0.05)
               for d in ((2, 1) if k else (1,))]  # RX of the last step, TX
        out.append({"t": t, "state": state, "dgs": dgs,
                    "pose": (k, t, vals[3], vals[4], vals[2]) if k % 10 == 0 else None,
                    "event": f"event at step {k}" if k % 37 == 5 else None})
    return out


def _pose(t: float, x: float, y: float, psi: float) -> PoseInFrame:
    m = PoseInFrame(frame_id="ned")
    m.timestamp.FromNanoseconds(EPOCH + round(t * 1e9))
    m.pose.position.x, m.pose.position.y = x, y
    m.pose.orientation.z, m.pose.orientation.w = math.sin(psi / 2), math.cos(psi / 2)
    return m


def _event(text: str, t: float) -> Log:
    return Log(level=Log.INFO, message=text, name="plant")


def write_per_step(path: Path, steps: list[dict]) -> None:
    """The per-step path: fresh messages, written at once, every step."""
    with McapLog(path, EPOCH, flush_sim_s=0.5) as log:
        for s in steps:
            if s["event"]:
                log.write("/plant/events", _event(s["event"], s["t"]), s["t"])
            state = pb.PlantState(**dict(zip(STATE, s["state"], strict=True)))
            items = [("/plant/state", state, None)]
            if s["pose"]:
                items.append(("/plant/pose", _pose(*s["pose"][1:]), s["t"]))
            items += [("/plant/mavlink", pb.MavlinkPacket(**dict(zip(PACKET, d, strict=True))),
                       None) for d in s["dgs"]]
            log.write_many(items)


class _Fills:
    """Fills as the plant's: one message object per channel, reused."""

    def __init__(self) -> None:
        self.state, self.pkt, self.pose = pb.PlantState(), pb.MavlinkPacket(), PoseInFrame()

    def fill_state(self, row: tuple) -> tuple:
        m = self.state
        (_, m.t_sim_s, m.wall_time_ns, m.step, m.v_mps, m.r_radps, m.psi_rad, m.x_m, m.y_m,
         m.rudder_rad, m.rudder_cmd_rad, m.u0_mps) = row
        return (("/plant/state", m, None),)

    def fill_packet(self, row: tuple) -> tuple:
        m = self.pkt
        _, m.t_sim_s, m.direction, m.data, m.wall_time_ns, m.peer, m.accepted = row
        return (("/plant/mavlink", m, None),)

    def fill_pose(self, row: tuple) -> tuple:
        _, t, x, y, psi = row
        self.pose.CopyFrom(_pose(t, x, y, psi))
        return (("/plant/pose", self.pose, t),)


def write_chunked(path: Path, steps: list[dict]) -> RowLog:
    """The chunked path: rows queued, a tick per step; events written directly."""
    f = _Fills()
    log = RowLog(path, EPOCH, flush_sim_s=0.5)
    with log:
        for s in steps:
            if s["event"]:
                log.write("/plant/events", _event(s["event"], s["t"]), s["t"])
            rows = [(f.fill_state, *s["state"])]
            if s["pose"]:
                rows.append((f.fill_pose, *s["pose"][1:]))
            rows += [(f.fill_packet, *d) for d in s["dgs"]]
            log.queue(rows)
            log.tick(s["t"])
    return log


def _messages(path: Path, **window: int) -> list[tuple]:
    with open(path, "rb") as fh:
        return [(c.topic, m.log_time, m.publish_time, m.sequence, m.data)
                for _, c, m in make_reader(fh).iter_messages(log_time_order=False, **window)]


def _chunks(path: Path) -> list[tuple[int, int, list[int]]]:
    """Each chunk's recorded (start, end) log times and its messages' log times."""
    out = []
    with open(path, "rb") as fh:
        for rec in StreamReader(fh, emit_chunks=True, validate_crcs=True).records:
            if isinstance(rec, Chunk):
                raw = zstandard.ZstdDecompressor().decompress(
                    rec.data, max_output_size=rec.uncompressed_size)
                times = []
                inner = StreamReader(io.BytesIO(raw), skip_magic=True).records
                with contextlib.suppress(EndOfFile):  # a chunk's records end without footer
                    for m in inner:
                        if isinstance(m, McapMessage):
                            times.append(m.log_time)
                out.append((rec.message_start_time, rec.message_end_time, times))
    return out


def test_chunked_rows_write_exactly_the_per_step_messages(tmp_path: Path) -> None:
    steps = _steps(STEPS)
    a, b = tmp_path / "per-step.mcap", tmp_path / "chunked.mcap"
    write_per_step(a, steps)
    write_chunked(b, steps)
    ref, got = _messages(a), _messages(b)
    n_msgs = STEPS + (2 * STEPS - 1) + len(range(0, STEPS, 10)) + len(range(5, STEPS, 37))
    assert len(ref) == n_msgs
    assert got == ref  # topics, log and publish times, sequences, bytes, file order
    # the chunked path did chunk: one chunk per 0.5 s of sim time, the last one partial
    chunks = _chunks(b)
    assert len(chunks) == 5
    assert sum(len(times) for *_, times in chunks) == n_msgs
    assert chunks[-1][1] == EPOCH + round((STEPS - 1) * DT_S * 1e9)
    # each chunk's recorded times are its messages' first and last: a reader selects
    # chunks by them (a time-window query), which must give what the per-step file holds
    for start, end, times in chunks:
        assert (start, end) == (min(times), max(times))
        for lo, hi in ((start, start + 1), (end, end + 1)):
            want = [m for m in ref if lo <= m[1] < hi]
            assert _messages(b, starting_at=lo, ending_before=hi) == want != []


def test_rows_reach_the_file_while_the_loop_is_idle(tmp_path: Path) -> None:
    """Rows queued by a loop that then waits (no tick, no close) are written by the
    writer's thread within its wall interval: a kill after that loses none of them."""
    path = tmp_path / "idle.mcap"
    f = _Fills()
    log = RowLog(path, EPOCH, flush_interval_s=0.2, flush_sim_s=0.5)
    try:
        log.queue([(f.fill_state, *s["state"]) for s in _steps(20)])  # never ticked
        size0 = path.stat().st_size
        deadline = time.monotonic() + 10.0
        while path.stat().st_size == size0 and time.monotonic() < deadline:
            time.sleep(0.02)  # the poll period, not a synchronisation
        with pytest.warns(McapRecoveryWarning):
            data = read_file(path)
        assert data["/plant/state"]["step"].tolist() == list(range(20))
    finally:
        log.close()


CHILD = textwrap.dedent(
    """
    import sys, time
    from auvlog.mcaplog.rows import RowLog
    from auvlog.proto import auvlog_pb2 as pb

    m = pb.PlantState()
    def fill(row):
        _, m.t_sim_s, m.wall_time_ns, m.step = row
        return (("/plant/state", m, None),)

    log = RowLog(sys.argv[1], 1_765_000_000_000_000_000, flush_sim_s=0.5)
    print("ready", flush=True)
    k = 0
    while True:
        t = k * 0.01
        log.queue(((fill, t, time.time_ns(), k),))
        log.tick(t)
        if k % 10 == 0:
            print(f"queued {k}", flush=True)
        k += 1
    """
)


def test_sigkill_of_a_lockstep_loop_loses_under_a_second_of_sim_time(tmp_path: Path) -> None:
    """A loop far faster than the wall clock (lockstep), killed: what it queued up to a
    second of sim time before the kill is in the recovered file, gapless."""
    path = tmp_path / "plant.mcap"
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    err = tmp_path / "child.err"
    with open(err, "w") as errf:
        proc = subprocess.Popen([sys.executable, "-c", CHILD, str(path)], cwd=ROOT, env=env,
                                stdout=subprocess.PIPE, stderr=errf, text=True)
    try:
        assert proc.stdout is not None
        assert proc.stdout.readline().strip() == "ready", err.read_text()
        queued = []
        for line in proc.stdout:  # until it has queued 3 s of sim time (an event)
            queued.append(int(line.split()[1]))
            if queued[-1] >= 300:
                break
        proc.send_signal(signal.SIGKILL)
        # the rest of its lines, through the same buffered reader (EOF: it is dead)
        queued += [int(ln.split()[1]) for ln in proc.stdout.read().splitlines()
                   if ln.startswith("queued ")]
        assert proc.wait(timeout=30) == -signal.SIGKILL
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=30)
    last_queued = max(queued)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", McapRecoveryWarning)
        steps = read_file(path)["/plant/state"]["step"].to_numpy().astype(int)
    assert (steps == range(len(steps))).all()  # a gapless prefix
    # the loop was killed before its next progress line: at step < last_queued + 10
    lost_s = (last_queued + 10 - steps[-1]) * 0.01
    assert lost_s <= 1.0, f"lost up to {lost_s:.2f} s of sim time"
