"""``McapTail``: incremental reading of a growing MCAP file.

Real files, real writers: a child process writes with ``McapLog`` while the test tails the
file; a finished file is also grown by hand in random slices (so records are torn at every
possible place). The union of all polls must equal ``read_file`` of the final file exactly.
"""

from __future__ import annotations

import os
import random
import struct
import subprocess
import sys
import textwrap
import time
import warnings
from pathlib import Path

import pandas as pd
import pytest
from foxglove_schemas_protobuf.Log_pb2 import Log

from auvlog.mcaplog import MAGIC, McapFormatError, McapLog, McapTail, read_file
from auvlog.proto import auvlog_pb2 as pb

ROOT = Path(__file__).resolve().parents[1]
EPOCH = 1_765_000_000_000_000_000

CHILD = textwrap.dedent(
    """
    import sys, time
    from foxglove_schemas_protobuf.Log_pb2 import Log
    from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
    from auvlog.mcaplog import McapLog
    from auvlog.proto import auvlog_pb2 as pb

    path, n = sys.argv[1], int(sys.argv[2])
    log = McapLog(path, 1_765_000_000_000_000_000, {"auvlog.run": {"process": "plant"}},
                  chunk_size=16 * 1024, flush_interval_s=0.05)
    print("ready", flush=True)
    for k in range(n):
        t = k * 0.01
        log.write("/plant/state", pb.PlantState(t_sim_s=t, wall_time_ns=time.time_ns(),
                                                step=k, psi_rad=0.001 * k, x_m=t))
        pose = PoseInFrame(frame_id="ned")
        pose.pose.position.x = t
        log.write("/plant/pose", pose, t_sim_s=t)
        if k % 97 == 0:
            ev = Log(level=2, message=f"event {k}", name="plant")
            ev.timestamp.FromNanoseconds(time.time_ns())
            log.write("/plant/events", ev, t_sim_s=t)
        if k == n // 2:
            log.metadata("auvlog.extra", {"half": str(k)})
            log.write("/plant/link", pb.LinkStats(t_sim_s=t, tx_packets=k,
                                                  latency_last_s=float("nan")))
        if k % 40 == 0:
            time.sleep(0.01)  # a SIL loop waits for its peer now and then
    log.close()
    print("closed", flush=True)
    """
)


def _union(polls: list[dict[str, pd.DataFrame]]) -> dict[str, pd.DataFrame]:
    by_topic: dict[str, list[pd.DataFrame]] = {}
    for got in polls:
        for topic, df in got.items():
            assert len(df), f"{topic}: a poll returned an empty frame"
            by_topic.setdefault(topic, []).append(df)
    return {t: pd.concat(dfs) for t, dfs in by_topic.items()}


def _assert_same(union: dict[str, pd.DataFrame], path: Path) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the final file must read cleanly
        final = read_file(path)
    assert final.complete
    assert set(union) == set(final.topics)
    for topic, df in final.topics.items():
        pd.testing.assert_frame_equal(union[topic], df, check_exact=True, obj=topic)


def test_tail_while_a_child_process_writes(tmp_path: Path) -> None:
    path = tmp_path / "plant.mcap"
    tail = McapTail(path)
    assert tail.poll() == {}  # the file does not exist yet
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    proc = subprocess.Popen([sys.executable, "-c", CHILD, str(path), "6000"], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    polls: list[dict[str, pd.DataFrame]] = []
    try:
        deadline = time.monotonic() + 120
        while proc.poll() is None and time.monotonic() < deadline:
            polls.append(tail.poll())
            time.sleep(0.02)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    assert "closed" in out
    polls.append(tail.poll())
    assert tail.finished and not tail.problem
    assert tail.poll() == {}  # nothing after the data end
    tail.close()
    nonempty = [p for p in polls if p]
    assert len(nonempty) >= 5, "the data should have arrived in several polls"
    _assert_same(_union(polls), path)
    assert tail.run_epoch_ns == EPOCH
    assert tail.metadata["auvlog.extra"] == {"half": "3000"}
    assert tail.schemas["/plant/state"] == "auvlog.PlantState"


def _write_file(path: Path, n: int) -> None:
    with McapLog(path, EPOCH, {"auvlog.run": {"process": "controller"}},
                 chunk_size=4 * 1024) as log:
        for k in range(n):
            t = k * 0.02
            log.write("/controller/command", pb.RudderCommand(t_sim_s=t, total_rad=0.01 * k))
            if k % 50 == 0:
                ev = Log(level=3, message=f"e{k}", name="controller")
                log.write("/controller/events", ev, t_sim_s=t)
            if k == n // 3:  # a channel that first appears late, in a later chunk
                log.write("/controller/guidance", pb.Guidance(t_sim_s=t, mode=2, wp_index=1))
                log.metadata("auvlog.late", {"k": str(k)})
            if k % 500 == 0:
                log.flush()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_growing_file_in_random_slices_tears_every_kind_of_record(tmp_path: Path,
                                                                  seed: int) -> None:
    src = tmp_path / "src.mcap"
    _write_file(src, 3000)
    data = src.read_bytes()
    dst = tmp_path / "growing.mcap"
    rng = random.Random(seed)
    tail = McapTail(dst)
    polls = [tail.poll()]
    with dst.open("wb", buffering=0) as fh:
        pos = 0
        fh.write(data[:3])  # shorter than the magic: nothing yet
        pos = 3
        polls.append(tail.poll())
        assert tail.offset == 0
        while pos < len(data):
            step = rng.choice([1, 7, 9, 30, 500, 3000, 20000])
            fh.write(data[pos:pos + step])
            pos += step
            polls.append(tail.poll())
            if rng.random() < 0.3:
                before = tail.bytes_read
                polls.append(tail.poll())  # nothing new: reads nothing
                assert tail.bytes_read == before
    assert tail.finished
    _assert_same(_union(polls), src)


def test_poll_cost_is_the_new_bytes_not_the_file_size(tmp_path: Path) -> None:
    src = tmp_path / "src.mcap"
    _write_file(src, 20000)
    data = src.read_bytes()
    dst = tmp_path / "growing.mcap"
    tail = McapTail(dst)
    step = 8 * 1024
    with dst.open("wb", buffering=0) as fh:
        for pos in range(0, len(data), step):
            fh.write(data[pos:pos + step])
            tail.poll()
    assert tail.finished
    # Every byte is read once, plus the torn tail of each poll read again (at most one
    # chunk, 4 KiB uncompressed here, per poll).
    polls = -(-len(data) // step)
    assert tail.bytes_read <= len(data) + polls * 8 * 1024
    assert tail.bytes_read < 3 * len(data)


def test_not_mcap_raises_and_bad_chunk_stops(tmp_path: Path) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_text("hello, this is not an mcap file")
    with pytest.raises(McapFormatError):
        McapTail(bad).poll()

    src = tmp_path / "src.mcap"
    _write_file(src, 2000)
    data = bytearray(src.read_bytes())
    # Flip a byte inside the compressed data of a chunk in the middle of the file.
    p, chunks = len(MAGIC), []
    while p + 9 <= len(data):
        op, ln = struct.unpack_from("<BQ", data, p)
        if op == 0x06:
            chunks.append((p, ln))
        if op == 0x0F:
            break
        p += 9 + ln
    start, ln = chunks[len(chunks) // 2]
    data[start + 9 + ln - 20] ^= 0xFF
    broken = tmp_path / "broken.mcap"
    broken.write_bytes(bytes(data))
    tail = McapTail(broken)
    got = tail.poll()
    assert "bad chunk record" in tail.problem and not tail.finished
    assert "/controller/command" in got
    good = read_file(src)["/controller/command"]
    assert 0 < len(got["/controller/command"]) < len(good)
    assert tail.poll() == {}
    assert data.startswith(MAGIC)
