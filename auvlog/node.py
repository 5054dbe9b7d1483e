"""One SIL process's plumbing: its MCAP log, its MAVLink link, heartbeats, events, stats.

The plant and the controller processes are each a ``Node``: the same logging of raw
datagrams, link statistics and events, so the two files read alike. A ``Node`` knows
nothing about the vehicle; the process on top of it does.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

from foxglove_schemas_protobuf.Log_pb2 import Log

from auvlog import exitcodes
from auvlog.addresses import LOOPBACK
from auvlog.errors import CliError
from auvlog.faults import FaultSpec
from auvlog.link import Heartbeat, Link, LinkStats
from auvlog.mcaplog import McapLog
from auvlog.proto import auvlog_pb2 as pb
from auvlog.record import RECORD_METADATA, RunRecord, record_metadata

LEVELS = {"debug": Log.DEBUG, "info": Log.INFO, "warning": Log.WARNING, "error": Log.ERROR}


def manifest_metadata(manifest: dict[str, Any]) -> dict[str, dict[str, str]]:
    """The run manifest as MCAP metadata records (string values; nested parts as JSON)."""
    return {
        "auvlog.manifest": {
            k: v if isinstance(v, str) else json.dumps(v, sort_keys=True)
            for k, v in manifest.items()
        }
    }


def _fresh(run_dir: Path, name: str) -> Path:
    """``name.mcap``, or ``name-2.mcap``, ... for a restarted process: never overwrite."""
    p = run_dir / f"{name}.mcap"
    k = 2
    while p.exists():
        p = run_dir / f"{name}-{k}.mcap"
        k += 1
    return p


class Stop(Exception):  # noqa: N818 (a control-flow signal, not an error)
    """SIGTERM/SIGINT arrived: finish the step, close the log, exit."""


class PeerLost(Exception):  # noqa: N818 (control flow)
    """The peer fell silent for longer than this side allows, or said it failed (the
    message, when given, says so)."""


class Failed(Exception):  # noqa: N818 (control flow)
    """This side cannot go on (its message is the event; ``code`` the exit code)."""

    def __init__(self, message: str, code: int) -> None:
        super().__init__(message)
        self.code = code


#: Exit codes of the SIL processes (the launcher names them in its last line).


class Node:
    """Log + link + heartbeat of one side (``name`` is "plant" or "controller")."""

    def __init__(
        self,
        name: str,
        run_dir: Path,
        record: RunRecord,
        *,
        port: int = 0,
        host: str = LOOPBACK,
        peer: tuple[str, int] | None,
        key: bytes | None,
        system_id: int,
        component_id: int,
        mav_type: int,
        log_mavlink: bool = True,
        log_enabled: bool = True,
        faults: FaultSpec | None = None,
        spin_s: float = 0.0,
    ) -> None:
        self.name = name
        self.run_dir = run_dir
        manifest = json.loads((run_dir / "manifest.json").read_text())
        self.manifest = manifest
        self.run_epoch_ns = int(manifest["run_epoch_ns"])
        self.t_sim_s = 0.0
        """Sim time of the step being worked on (stamps datagrams and events)."""
        # Crash loss bound: a chunk is handed to the OS after flush_s of wall time. In real
        # time that must stay under 1 s of *sim* time at any --speed.
        flush_s = 0.5
        if record.mode == "realtime":
            flush_s = min(0.5, 0.4 / record.speed)
        # Bind first: a busy --port is one line and leaves no MCAP file behind.
        hook = self._on_datagram if (log_enabled and log_mavlink) else None
        try:
            self.link = Link(host, port, peer=peer, system_id=system_id,
                             component_id=component_id, signing_key=key, on_datagram=hook,
                             faults=faults, spin_s=spin_s)
        except OSError as exc:
            raise CliError(f"--port {port}: cannot bind {host}:{port} ({exc.strerror})") from None
        self.log_path = _fresh(run_dir, name)
        metadata = {**manifest_metadata(manifest), RECORD_METADATA: record_metadata(record)}
        self.log = (
            McapLog(self.log_path, self.run_epoch_ns, metadata, flush_interval_s=flush_s)
            if log_enabled
            else None
        )
        self._pkt = pb.MavlinkPacket()
        #: Datagrams seen but not yet logged: (t_sim_s, direction, data, wall ns, peer,
        #: accepted). Logged by :meth:`flush_datagrams`, after the step's answer is out.
        self._datagrams: list[tuple[float, int, bytes, int, str, bool]] = []
        self.hb = Heartbeat(self.link, mav_type=mav_type)
        if self.log is not None:
            # What the launcher adds to manifest.json later (ports, pids), from this side.
            self.log.metadata(f"auvlog.{name}.start", {
                "address": f"{self.link.address[0]}:{self.link.address[1]}",
                "peer": f"{peer[0]}:{peer[1]}" if peer else "", "pid": str(os.getpid()),
                "signing": str(key is not None).lower(),
                "faults": json.dumps(asdict(faults) if faults is not None else {}),
            })
        self.rejected_values = 0
        self.resent = 0
        self._topic = f"/{name}/mavlink"
        self._stopping = False
        signal.signal(signal.SIGTERM, self._on_signal)
        signal.signal(signal.SIGINT, self._on_signal)

    def _on_signal(self, signum: int, frame: object) -> None:
        self._stopping = True

    def check_stop(self) -> None:
        if self._stopping:
            raise Stop()

    def _on_datagram(self, direction: int, data: bytes, wall_ns: int, peer: str,
                     accepted: bool) -> None:
        # Queued, not written: logging a datagram must not delay the answer to it.
        self._datagrams.append((self.t_sim_s, direction, data, wall_ns, peer, accepted))
        if len(self._datagrams) >= 64:  # a flood between steps (fuzzing): bound the queue
            self.flush_datagrams()

    def flush_datagrams(self) -> None:
        """Log the queued datagrams on /<name>/mavlink (call it once a step's reply is out)."""
        q = self._datagrams
        if not q or self.log is None:
            q.clear()
            return
        # One message object reused: per-datagram work is the serialisation alone.
        m, write, topic = self._pkt, self.log.write, self._topic
        for m.t_sim_s, m.direction, m.data, m.wall_time_ns, m.peer, m.accepted in q:
            write(topic, m)
        q.clear()

    def write(self, topic: str, msg: Any, t_sim_s: float | None = None) -> None:
        """Log ``msg`` (its own t_sim_s, or the one given for Foxglove messages)."""
        if self.log is not None:
            self.log.write(topic, msg, t_sim_s)

    def event(self, text: str, level: str = "info") -> None:
        """An event on /<name>/events (and on stderr for warnings and errors)."""
        if level in ("warning", "error"):
            print(f"{self.name}: {text}", file=sys.stderr, flush=True)
        if self.log is None:
            return
        m = Log(level=LEVELS[level], message=text, name=self.name)
        ts = self.run_epoch_ns + round(self.t_sim_s * 1e9)
        m.timestamp.seconds, m.timestamp.nanos = divmod(ts, 1_000_000_000)
        self.log.write(f"/{self.name}/events", m, t_sim_s=self.t_sim_s)

    def stats(self) -> LinkStats:
        s = self.link.stats
        s.rejected_values = self.rejected_values
        s.resent = self.resent
        return s

    def log_stats(self, latency: tuple[float, float, float] | None = None) -> None:
        """Link statistics on /<name>/link; latency = (last, p50, max) in s if measured."""
        if self.log is None:
            return
        s = self.stats()
        nan = float("nan")
        last, p50, mx = latency or (nan, nan, nan)
        self.log.write(f"/{self.name}/link", pb.LinkStats(
            t_sim_s=self.t_sim_s, wall_time_ns=time.time_ns(), tx_packets=s.tx_packets,
            rx_packets=s.rx_packets, tx_bytes=s.tx_bytes, rx_bytes=s.rx_bytes,
            bad_crc=s.bad_crc, bad_signature=s.bad_signature,
            unsigned_rejected=s.unsigned_rejected + s.replayed,
            lost_by_sequence=s.lost_by_sequence, unknown_msgid=s.unknown_msgid,
            oversize=s.oversize, rejected_values=s.rejected_values, resent=s.resent,
            duplicates=s.duplicates, latency_last_s=last, latency_p50_s=p50,
            latency_max_s=mx,
        ))

    def run(self, body: Callable[[], None], lost: Callable[[], str]) -> tuple[int, str]:
        """Run a process body; a lost peer or a signal ends it with an event and a clean
        log (footer written). Returns (exit code, status); ``lost()`` says what was lost."""
        status, code = "completed", exitcodes.OK
        try:
            body()
        except PeerLost as exc:
            status, code = "peer lost", exitcodes.PEER_LOST
            self.event(str(exc) or lost(), "error")
        except Stop:
            status, code = "stopped", exitcodes.INTERRUPTED
            self.event(f"stopped by signal at t = {self.t_sim_s:.2f} s", "warning")
        except Failed as exc:
            status, code = "failed", exc.code
            self.event(str(exc), "error")
            print(f"{self.name}: {exc}", file=sys.stderr, flush=True)
        except Exception as exc:
            # a bug: say it in the log (which still gets its footer), then the traceback
            status = "crashed"
            self.event(f"crashed at t = {self.t_sim_s:.2f} s: {type(exc).__name__}: {exc}",
                       "error")
            raise
        finally:
            self.close(status)
        return code, status

    def close(self, status: str) -> None:
        """Final stats and status record, then close the file (footer written)."""
        if self.log is not None and not self.log.closed:
            self.flush_datagrams()
            self.log_stats()
            self.log.metadata(f"auvlog.{self.name}.end", {
                "status": status, "t_sim_s": repr(self.t_sim_s),
                "end_wall_ns": str(time.time_ns()),
                "link_stats": json.dumps(self.stats().as_dict()),
                "faults_injected": json.dumps(
                    asdict(self.link.faults.counts) if self.link.faults else {}),
            })
            self.log.close()
        self.link.close()
