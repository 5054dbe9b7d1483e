"""One SIL process's plumbing: its MCAP log, its MAVLink link, heartbeats, events, stats.

The plant and the controller processes are each a ``Node``: the same logging of raw
datagrams, link statistics and events, so the two files read alike. A ``Node`` knows
nothing about the vehicle; the process on top of it does.

How a process ends is in its MCAP end record (``auvlog.<name>.end``: status, exit code,
reason) and in its exit code (``auvlog.exitcodes``). A process started by the launcher
(``AUVLOG_PARENT_PID`` set) dies with it: Linux sends it SIGHUP when the launcher dies
(``PR_SET_PDEATHSIG``; elsewhere a thread watches the parent pid), and SIGHUP, SIGTERM and
SIGINT all end the run the same clean way (log closed, footer written).
"""

from __future__ import annotations

import ctypes
import json
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import asdict
from pathlib import Path
from typing import Any

from foxglove_schemas_protobuf.Log_pb2 import Log

from auvlog import exitcodes
from auvlog.addresses import LOOPBACK
from auvlog.errors import CliError
from auvlog.faults import FaultSpec
from auvlog.link import Heartbeat, Link, LinkStats, Rejected
from auvlog.mcaplog import LogWriteError
from auvlog.mcaplog.rows import RowLog
from auvlog.progress import say
from auvlog.proto import auvlog_pb2 as pb
from auvlog.record import RECORD_METADATA, RunRecord, record_metadata
from auvlog.spin import AdaptiveSpin

#: At most this many /<name>/rejected summaries are logged per wall second: a flood of
#: hostile datagrams costs bounded disk (the rest are counted, see RejectedDatagram).
REJECTED_PER_S = 20
#: Environment variable naming the launcher's pid: a child that has it dies with it.
PARENT_ENV = "AUVLOG_PARENT_PID"
#: Sim seconds of log a SIGKILL may lose at most (chunks closed by sim time too: lockstep
#: runs many times faster than the wall clock; docs/reliability.md). The step's messages
#: wait as rows until their chunk closes (auvlog.mcaplog.rows): one encoding per chunk.
FLUSH_SIM_S = 0.5
_PR_SET_PDEATHSIG = 1  # linux/prctl.h

LEVELS = {"debug": Log.DEBUG, "info": Log.INFO, "warning": Log.WARNING, "error": Log.ERROR}


def spin_record(adaptive: AdaptiveSpin | None) -> dict[str, str]:
    """The end record's ``spin`` field: what the adaptive wait did (JSON of
    :meth:`AdaptiveSpin.summary`: switches, waits polled / slept, the host's idle poll +
    yield cost it measured); none for a fixed ``--spin-us``."""
    return {} if adaptive is None else {"spin": json.dumps(adaptive.summary())}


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


def die_with_parent(sig: int = signal.SIGHUP, parent: int | None = None) -> str:
    """Have ``sig`` sent to this process when its parent ``parent`` (default: the pid in
    ``AUVLOG_PARENT_PID``, if set) dies, also when it already has. Returns how: "prctl",
    "watch" or "" (not asked)."""
    if parent is None:
        try:
            parent = int(os.environ.get(PARENT_ENV, ""))
        except ValueError:
            return ""
    how = "watch"
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            if libc.prctl(_PR_SET_PDEATHSIG, int(sig), 0, 0, 0) == 0:
                how = "prctl"
        except (OSError, AttributeError):
            pass
    if how == "watch":
        def watch() -> None:
            while os.getppid() == parent:
                time.sleep(0.5)
            os.kill(os.getpid(), sig)

        threading.Thread(target=watch, name="parent-watch", daemon=True).start()
    elif os.getppid() != parent:  # it died before prctl: the signal will never come
        os.kill(os.getpid(), sig)
    return how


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
        peer_ids: frozenset[tuple[int, int]] | None = None,
        peer_types: frozenset[str] | None = None,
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
                             faults=faults, spin_s=spin_s,
                             on_rejected=self._on_rejected if log_enabled else None,
                             peer_ids=peer_ids, peer_types=peer_types)
        except OSError as exc:
            raise CliError(f"--port {port}: cannot bind {host}:{port} ({exc.strerror})") from None
        self.log_path = _fresh(run_dir, name)
        metadata = {**manifest_metadata(manifest), RECORD_METADATA: record_metadata(record)}
        self.log = (
            RowLog(self.log_path, self.run_epoch_ns, metadata, flush_interval_s=flush_s,
                   flush_sim_s=FLUSH_SIM_S)
            if log_enabled
            else None
        )
        self._pkt = pb.MavlinkPacket()
        #: Datagrams seen, as rows (fill, t_sim_s, direction, data, wall ns, peer, accepted)
        #: queued on the log by :meth:`flush_datagrams` after the step's own rows.
        self._datagrams: list[tuple] = []
        self._rej = pb.RejectedDatagram()
        self._rej_second = -1  # the wall second (int) of the last logged summary
        self._rej_in_second = 0
        self.rejected_unlogged = 0
        """Rejected datagrams over the per-second cap, not yet in a logged summary."""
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
        self._signal = 0
        for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
            signal.signal(sig, self._on_signal)
        self.parent_watch = die_with_parent()
        #: Process CPU time (s, user + sys, all threads) when :meth:`run` began: the end
        #: record's ``run_cpu_s`` is the CPU of the run itself, without the start-up
        #: (imports, the controller's design).
        self.cpu_at_run = time.process_time()

    def _on_signal(self, signum: int, frame: object) -> None:
        self._stopping = True
        self._signal = signum

    def _stop_reason(self) -> str:
        at = f"at t = {self.t_sim_s:.2f} s"
        if self._signal == signal.SIGHUP:
            return f"stopped {at}: the launcher is gone (SIGHUP)"
        name = signal.Signals(self._signal).name if self._signal else "signal"
        return f"stopped by {name} {at}"

    def check_stop(self) -> None:
        if self._stopping:
            raise Stop()

    def _on_datagram(self, direction: int, data: bytes, wall_ns: int, peer: str,
                     accepted: bool) -> None:
        # A row, not a message: logging a datagram must not delay the answer to it.
        self._datagrams.append((self._fill_datagram, self.t_sim_s, direction, data, wall_ns,
                                peer, accepted))
        if len(self._datagrams) >= 64:  # a flood between steps (fuzzing): bound the queue
            self.flush_datagrams()

    def _on_rejected(self, r: Rejected) -> None:
        """A bounded summary on /<name>/rejected (never the datagram: it may be an
        outsider's 60 kB), at most :data:`REJECTED_PER_S` a wall second."""
        second = r.wall_time_ns // 1_000_000_000
        if second != self._rej_second:
            self._rej_second, self._rej_in_second = second, 0
        if self._rej_in_second >= REJECTED_PER_S or self.log is None:
            self.rejected_unlogged += 1
            return
        self._rej_in_second += 1
        m = self._rej
        m.t_sim_s, m.wall_time_ns, m.peer, m.size_bytes = self.t_sim_s, r.wall_time_ns, \
            r.peer, r.size
        m.reason, m.head, m.suppressed = r.reason, r.head, self.rejected_unlogged
        self.rejected_unlogged = 0
        self.log.write(f"/{self.name}/rejected", m)

    def _fill_datagram(self, row: tuple) -> tuple[tuple[str, Any, None]]:
        """A datagram row as its /<name>/mavlink message (one object, reused)."""
        m = self._pkt
        _, m.t_sim_s, m.direction, m.data, m.wall_time_ns, m.peer, m.accepted = row
        return ((self._topic, m, None),)

    def flush_datagrams(self, step: Iterable[tuple] = ()) -> None:
        """Queue the step's own rows (``step``: ``(fill, value, ...)`` tuples,
        :mod:`auvlog.mcaplog.rows`), then the datagrams seen so far, on the log, and tell
        it the step at :attr:`t_sim_s` is logged (call it once the step's reply is out).
        Nothing is encoded here unless the chunk closes."""
        q, log = self._datagrams, self.log
        if log is None:
            q.clear()
            return
        log.queue(step)
        if q:
            log.queue(q)
            q.clear()
        log.tick(self.t_sim_s)

    def queue(self, row: tuple) -> None:
        """Queue one row ``(fill, value, ...)`` on the log now (before the datagrams seen
        so far), encoded when its chunk closes."""
        if self.log is not None:
            self.log.queue((row,))

    def write(self, topic: str, msg: Any, t_sim_s: float | None = None) -> None:
        """Log ``msg`` (its own t_sim_s, or the one given for Foxglove messages)."""
        if self.log is not None:
            self.log.write(topic, msg, t_sim_s)

    def event(self, text: str, level: str = "info") -> None:
        """An event on /<name>/events (and on stderr for warnings and errors)."""
        if level in ("warning", "error"):
            say(f"{self.name}: {text}", sys.stderr)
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
        """Run a process body; a lost peer, a signal, a failure or a full disk ends it with
        an event and a closed log (footer written where the disk allows). Returns (exit
        code, status); ``lost()`` says what was lost. An unexpected exception is recorded
        as "crashed" (never "completed") and re-raised: a bug shows its traceback."""
        self.cpu_at_run = time.process_time()
        try:
            outcome = self._outcome(body, lost)
        except BaseException as exc:
            self._end("crashed", exitcodes.FAILED, f"crashed at t = {self.t_sim_s:.2f} s: "
                      f"{type(exc).__name__}: {exc}", "error")
            raise
        return self._end(*outcome)

    def _outcome(self, body: Callable[[], None],
                 lost: Callable[[], str]) -> tuple[str, int, str, str]:
        """(status, exit code, reason, event level) of running body."""
        try:
            body()
        except PeerLost as exc:
            return "peer lost", exitcodes.PEER_LOST, str(exc) or lost(), "error"
        except Stop:
            return "stopped", exitcodes.INTERRUPTED, self._stop_reason(), "warning"
        except Failed as exc:
            status = "no progress" if exc.code == exitcodes.NO_PROGRESS else "failed"
            return status, exc.code, str(exc), "error"
        except LogWriteError as exc:
            return "disk full", exitcodes.DISK_FULL, self._disk_full(exc), "error"
        return "completed", exitcodes.OK, "", "info"

    def _disk_full(self, exc: OSError) -> str:
        return (f"disk full: cannot write {exc.filename} ({exc.strerror}) at t = "
                f"{self.t_sim_s:.2f} s; stopped")

    def _end(self, status: str, code: int, why: str, level: str) -> tuple[int, str]:
        """The reason as an event, the end record, the log closed; (code, status)."""
        try:
            if why:
                self.event(why, level)
            self.close(status, code, why)
        except LogWriteError as exc:  # the disk filled up while closing
            if status != "disk full":
                status, code = "disk full", exitcodes.DISK_FULL
                say(f"{self.name}: {self._disk_full(exc)}", sys.stderr)
            self.close(status, code, why)  # the broken log is only closed now
        return code, status

    def close(self, status: str, code: int | None = None, why: str = "") -> None:
        """Final stats and the end record (status, exit code, reason), then close the
        file (footer written)."""
        try:
            if self.log is not None and not self.log.closed:
                self.flush_datagrams()
                self.log_stats()
                cpu = time.process_time()
                self.log.metadata(f"auvlog.{self.name}.end", {
                    "status": status, "t_sim_s": repr(self.t_sim_s),
                    "exit_code": "" if code is None else str(code), "reason": why,
                    "end_wall_ns": str(time.time_ns()),
                    "link_stats": json.dumps(self.stats().as_dict()),
                    **spin_record(self.link.adaptive),
                    "faults_injected": json.dumps(
                        asdict(self.link.faults.counts) if self.link.faults else {}),
                    "cpu_s": repr(cpu),
                    "run_cpu_s": repr(cpu - self.cpu_at_run),
                })
                self.log.close()
        finally:
            if self.log is not None and self.log.error is not None:
                self.log.close()  # broken: closes the file, raises nothing more
            self.link.close()
