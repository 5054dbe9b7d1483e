"""The lean receive path of a lockstep step (auvlog.rxcheck.StepRx) keeps every check.

StepRx takes the datagram a step expects in one pass without objects, and hands anything
else to RxChecker.parse. Each test below feeds it a datagram that fails exactly one
check and would pass all the others: the lean path must refuse it (and change nothing),
parse must then count it where it always did. A run's counters must be those of parse
alone, datagram for datagram. Pure bytes (the socket is not what is tested; the one
test over real UDP is the last).
"""

from __future__ import annotations

import hashlib
import math
import struct
import sys
import types
from pathlib import Path

import pytest
from fastcrc import crc16

from auvlog.codec import pack_values
from auvlog.link import Link
from auvlog.rxcheck import (
    NEW_STREAM_MAX_AGE,
    LinkStats,
    RxChecker,
    StepRx,
    mavlink2,
    signing_timestamp_now,
)
from auvlog.sim.processes.messages import (
    ACTUATOR_SPEC,
    ATTITUDE_SPEC,
    POSITION_SPEC,
    actuator_message,
    sensor_messages,
)
from auvlog.sim.processes.plant import PlantProcess
from auvlog.sim.wire import SensorPacket

KEY = bytes(range(32))
PLANT, CONTROLLER = (1, 25), (1, 1)
SPECS = (ATTITUDE_SPEC, POSITION_SPEC)


def _sensors(k: int) -> list:
    # vz and vy zero: LOCAL_POSITION_NED goes with trailing zeros dropped (the usual case)
    return sensor_messages(SensorPacket(step=k, t_ms=10 * k, yaw=0.01 * k, yawspeed=0.02,
                                        x=1.0 + k, y=-2.0, vx=0.5, vy=0.0))


@pytest.fixture
def sender():
    with Link(system_id=PLANT[0], component_id=PLANT[1], signing_key=KEY) as link:
        yield link


def _receiver(key: bytes | None = KEY) -> tuple[RxChecker, StepRx]:
    mav = mavlink2.MAVLink(None, srcSystem=CONTROLLER[0], srcComponent=CONTROLLER[1])
    chk = RxChecker(key, mav, LinkStats())
    return chk, StepRx(chk, SPECS, PLANT)


def _started(sender: Link) -> tuple[RxChecker, StepRx]:
    """A receiver that knows the plant's stream and sequence (its first datagram went
    through parse, as a run's first one does), and the lean path takes the next."""
    chk, step = _receiver()
    first = sender.encode(_sensors(0))
    assert not step.check(first)  # a new stream: parse's
    assert len(chk.parse(first)) == 2
    assert step.check(sender.encode(_sensors(1)))
    assert step.values[0][0] == 10 and step.values[1][1] == 2.0
    return chk, step


def _resign(pkt: bytearray, key: bytes = KEY) -> None:
    """Recompute a signed packet's signature over its (altered) bytes."""
    pkt[-6:] = hashlib.sha256(key + bytes(pkt[:-6])).digest()[:6]


def _refused(chk: RxChecker, step: StepRx, data: bytes, counter: str) -> None:
    """The lean path refuses data and changes nothing; parse then counts it in counter."""
    before = chk.stats.as_dict()
    streams, seqs = dict(chk._streams), dict(chk._last_seq)
    assert not step.check(data)
    assert chk.stats.as_dict() == before and chk._streams == streams
    assert chk._last_seq == seqs
    chk.parse(data)
    assert getattr(chk.stats, counter) > before[counter], counter


def test_the_lean_path_takes_the_step_with_the_values_parse_gives(sender):
    chk, step = _started(sender)
    for k in range(2, 40):
        data = sender.encode(_sensors(k))
        twin, _ = _receiver()  # parse of the same bytes from the same state
        twin._streams, twin._last_seq = dict(chk._streams), dict(chk._last_seq)
        want = [p.values for p in twin.parse(data)]
        assert step.check(data)
        assert step.values == want
        assert chk._streams == twin._streams and chk._last_seq == twin._last_seq
    assert chk.stats.rx_packets == 2 * 40 and chk.stats.as_dict() == {
        **LinkStats().as_dict(), "rx_packets": 80}


def test_a_bad_crc_is_refused_even_when_the_signature_matches(sender):
    chk, step = _started(sender)
    data = sender.encode(_sensors(2))
    first = data[1] + 25
    att, pos = bytearray(data[:first]), data[first:]
    att[14] ^= 0x01  # a payload bit of the attitude: its CRC no longer matches
    _resign(att)  # ... but its signature does: only the CRC check can refuse it
    _refused(chk, step, bytes(att) + pos, "bad_crc")


def test_a_bad_signature_is_refused(sender):
    chk, step = _started(sender)
    bad = bytearray(sender.encode(_sensors(2)))
    bad[-1] ^= 0x01
    _refused(chk, step, bytes(bad), "bad_signature")


def test_a_signature_with_another_key_is_refused(sender):
    chk, step = _started(sender)
    data = bytearray(sender.encode(_sensors(2)))
    first = data[1] + 25
    one, two = data[:first], data[first:]
    _resign(one, bytes(32))
    _resign(two, bytes(32))
    _refused(chk, step, bytes(one + two), "bad_signature")


def test_a_replayed_datagram_is_refused(sender):
    chk, step = _started(sender)
    data = sender.encode(_sensors(2))
    assert step.check(data)
    _refused(chk, step, data, "replayed")


def _unclocked(link: Link, msgs: list) -> bytes:
    """link.encode(msgs) without moving the signing timestamp up to the wall clock."""
    out = []
    for m in msgs:
        out.append(pack_values(m.spec, m.values, link.mav))
        link.mav.seq = (link.mav.seq + 1) & 0xFF
    return b"".join(out)


@pytest.mark.parametrize("behind", [0, 1000])
def test_a_packet_whose_timestamp_does_not_advance_is_refused(sender, behind):
    chk, step = _started(sender)
    # the stream's last timestamp (or older), in sequence: only the replay window refuses
    sender.mav.signing.timestamp = chk._streams[(0, *PLANT)] - behind
    _refused(chk, step, _unclocked(sender, _sensors(2)), "replayed")


def test_a_new_stream_goes_to_parse_which_refuses_one_too_old(sender):
    """A stream the receiver has not seen (here a new link id) is parse's to judge
    against the clock: one more than NEW_STREAM_MAX_AGE old is a replay."""
    chk, step = _started(sender)
    sender.mav.signing.link_id = 7
    sender.mav.signing.timestamp = signing_timestamp_now() - 2 * NEW_STREAM_MAX_AGE
    _refused(chk, step, _unclocked(sender, _sensors(2)), "replayed")


def test_the_second_packet_must_advance_on_the_first(sender):
    chk, step = _started(sender)
    data = bytearray(_unclocked(sender, _sensors(2)))
    first = data[1] + 25
    ts = first + data[first + 1] + 13  # header, payload, CRC, link id: the timestamp
    data[ts:ts + 6] = data[data[1] + 13:data[1] + 19]  # the position's := the attitude's
    second = data[first:]
    _resign(second)
    _refused(chk, step, bytes(data[:first] + second), "replayed")


def test_a_datagram_from_other_ids_is_refused_by_the_lean_path():
    """Another sender with the key (a ground station, say), in sequence and fresh: the
    lean path must not take it as the plant's step (parse accepts it as what it is)."""
    with Link(system_id=PLANT[0], component_id=PLANT[1], signing_key=KEY) as plant, \
            Link(system_id=2, component_id=PLANT[1], signing_key=KEY) as other:
        chk, step = _started(plant)
        other.mav.seq = (chk._last_seq[PLANT] + 1) & 0xFF
        other.mav.signing.timestamp = chk._streams[(0, *PLANT)] + 1000
        chk._streams[(0, 2, PLANT[1])] = 0  # its stream known too: only the ids differ
        chk._last_seq[(2, PLANT[1])] = (other.mav.seq - 1) & 0xFF
        data = other.encode(_sensors(2))
        assert not step.check(data)
        assert [(p.sysid, p.compid) for p in chk.parse(data)] == [(2, PLANT[1])] * 2


def test_the_wrong_message_type_or_order_is_refused(sender):
    _, step = _started(sender)
    att, pos = _sensors(2)
    assert not step.check(sender.encode([pos, att]))
    assert not step.check(sender.encode([att]))  # one packet short
    assert not step.check(sender.encode([att, pos, att]))  # one more


def test_a_gap_in_the_sequence_goes_to_parse_which_counts_the_loss(sender):
    chk, step = _started(sender)
    sender.encode(_sensors(2))  # lost on the way
    _refused(chk, step, sender.encode(_sensors(3)), "lost_by_sequence")
    assert chk.stats.lost_by_sequence == 2
    assert step.check(sender.encode(_sensors(4)))  # in order again: lean


def test_unsigned_packets_are_refused_when_signing_is_on(sender):
    chk, step = _started(sender)
    with Link(system_id=PLANT[0], component_id=PLANT[1]) as unsigned:
        unsigned.mav.seq = (chk._last_seq[PLANT] + 1) & 0xFF
        _refused(chk, step, unsigned.encode(_sensors(2)), "unsigned_rejected")


def test_truncated_and_trailing_bytes_are_refused(sender):
    chk, step = _started(sender)
    data = sender.encode(_sensors(2))
    _refused(chk, step, data[:-1], "parse_errors")
    _, step2 = _started(sender)
    assert not step2.check(sender.encode(_sensors(3)) + b"\x00")


def test_a_receiver_cannot_expect_its_own_ids():
    chk, _ = _receiver()
    with pytest.raises(ValueError, match="own ids"):
        StepRx(chk, SPECS, CONTROLLER)


def test_without_a_key_the_lean_path_takes_unsigned_steps():
    with Link(system_id=PLANT[0], component_id=PLANT[1]) as plain:
        chk, step = _receiver(None)
        first = plain.encode(_sensors(0))
        assert not step.check(first)
        chk.parse(first)
        assert step.check(plain.encode(_sensors(1)))
        bad = bytearray(plain.encode(_sensors(2)))
        bad[14] ^= 0x01
        _refused(chk, step, bytes(bad), "bad_crc")


def _frame(spec, payload: bytes, seq: int, ts: int, link_id: int = 0) -> bytes:
    """One signed MAVLink 2 packet from the plant, built byte by byte (any payload
    length, any link id), with a valid CRC and signature."""
    mid = spec.msgid
    body = bytes([0xFD, len(payload), 1, 0, seq & 0xFF, *PLANT,
                  mid & 0xFF, (mid >> 8) & 0xFF, mid >> 16]) + payload
    crc = crc16.mcrf4xx(spec.crc_extra, crc16.mcrf4xx(body[1:], 0xFFFF))
    body += struct.pack("<H", crc) + bytes([link_id]) + ts.to_bytes(6, "little")
    return body + hashlib.sha256(KEY + body).digest()[:6]


def _step(chk: RxChecker, payloads, link_ids=(0, 0), seq_from: int = 1) -> bytes:
    """The plant's next datagram (ATTITUDE, LOCAL_POSITION_NED) with these payloads: in
    sequence from the last one + seq_from, each timestamp one unit after the last."""
    seq, ts = chk._last_seq[PLANT], max(chk._streams.values())
    return b"".join(_frame(spec, p, seq + seq_from + k, ts + 1 + k, link)
                    for k, (spec, p, link) in enumerate(zip(SPECS, payloads, link_ids,
                                                                strict=True)))


def _payloads(k: int) -> list[bytes]:
    return [m.spec.wire.pack(*m.values) for m in _sensors(k)]


def _parse_twin(chk: RxChecker, data: bytes) -> tuple[list, RxChecker]:
    """What parse makes of data from chk's state (on a copy of it)."""
    twin, _ = _receiver()
    twin._streams, twin._last_seq = dict(chk._streams), dict(chk._last_seq)
    return [p.values for p in twin.parse(data)], twin


def test_the_hand_built_step_is_taken_and_one_byte_payloads_too(sender):
    """A payload cut to its first byte (all the rest zeros, dropped by the sender) is as
    valid as a whole one: the lean path takes it with parse's values."""
    chk, step = _started(sender)
    data = _step(chk, _payloads(2))
    want, _ = _parse_twin(chk, data)
    assert step.check(data) and step.values == want
    data = _step(chk, [b"\x05", b"\x06"])
    want, _ = _parse_twin(chk, data)
    assert want[0][0] == 5 and want[1][0] == 6 and not any(want[0][1:])
    assert step.check(data) and step.values == want


def test_a_payload_longer_than_its_type_goes_to_parse(sender):
    """One byte more than the type's payload (signed, CRC right): parse takes the type's
    bytes and drops the rest; the lean path leaves it to parse, without raising."""
    chk, step = _started(sender)
    whole = _payloads(2)
    data = _step(chk, [p + b"\x01" for p in whole])
    want, _ = _parse_twin(chk, data)
    assert not step.check(data)
    assert [p.values for p in chk.parse(data)] == want == [
        spec.wire.unpack(p) for spec, p in zip(SPECS, whole, strict=True)]


def test_a_second_packet_on_another_link_id_goes_to_parse(sender):
    """The two packets of a step on two signing streams: the second is a new stream,
    parse's to judge against the clock (it is fresh here: accepted as its own stream)."""
    chk, step = _started(sender)
    data = _step(chk, _payloads(2), link_ids=(0, 7))
    streams = dict(chk._streams)
    assert not step.check(data) and chk._streams == streams
    assert len(chk.parse(data)) == 2 and (7, *PLANT) in chk._streams


def test_a_sender_in_a_run_of_duplicates_goes_to_parse(sender):
    """After duplicates (seqs at or behind the last one, fresh and signed), the next step
    in sequence is parse's: it ends the run (a restart is counted by runs in a row)."""
    chk, step = _started(sender)
    dup = _step(chk, _payloads(2), seq_from=-1)  # the last seq - 1 and the last seq
    assert not step.check(dup)
    assert len(chk.parse(dup)) == 2 and chk.stats.duplicates == 2
    assert chk._behind_run[PLANT] == 2
    data = _step(chk, _payloads(3))
    assert not step.check(data)
    assert len(chk.parse(data)) == 2 and chk._behind_run[PLANT] == 0
    assert step.check(_step(chk, _payloads(4)))  # the run over: lean again


@pytest.mark.parametrize("tail", [b"\xfd", b"\xfd\x1c", b"\xfe"])
@pytest.mark.parametrize("where", ["after the step", "for its second packet"])
def test_a_marker_too_short_for_a_header_goes_to_parse(sender, tail, where):
    """A packet marker (and a length) too short to be a header, after the step's packets
    or where its second packet should start: the lean path refuses it without reading
    past the end; parse takes the whole packets and counts the tail as one parse error."""
    chk, step = _started(sender)
    data = _step(chk, _payloads(2))
    if where != "after the step":
        data = data[:data[1] + 25]  # the attitude alone
    _refused(chk, step, data + tail, "parse_errors")
    assert chk.stats.parse_errors == 1
    assert chk.stats.rx_packets == 2 * 2 + (2 if where == "after the step" else 1)


def _plant_stub() -> PlantProcess:
    """PlantProcess._command needs only the node's counter and the completion flag."""
    p = object.__new__(PlantProcess)
    p.node, p.complete = types.SimpleNamespace(rejected_values=0), False
    return p


def test_the_plant_takes_only_the_command_stamped_with_its_step():
    p = _plant_stub()
    assert p._command(120_000, 0, 0.25, 120) == 0.25
    assert p._command(110_000, 0, 0.25, 120) is None  # an answer to the step before
    assert p._command(130_000, 0, 0.25, 120) is None
    assert p._command(120_000, 0, math.nan, 120) is None
    assert p._command(110_000, 0, 1e4, 120) is None  # out of range, whatever its step
    assert p.node.rejected_values == 2 and not p.complete
    assert p._command(120_000, 1, 0.0, 120) == 0.0 and p.complete


def test_over_udp_the_link_returns_the_step_and_logs_it_as_any_datagram():
    seen: list[tuple] = []
    with Link(system_id=CONTROLLER[0], component_id=CONTROLLER[1], signing_key=KEY) as ctl, \
            Link(system_id=PLANT[0], component_id=PLANT[1], signing_key=KEY,
                 peer_ids=frozenset({CONTROLLER}), on_datagram=lambda *a: seen.append(a),
                 peer=ctl.address) as plant:
        ctl.peer = plant.address
        step = plant.step_rx((ACTUATOR_SPEC,), CONTROLLER)
        for k in range(3):
            ctl.send([actuator_message(10 * k, 0.125 * k, k == 2)])
            got = plant.recv(2.0, step)
            assert (got is step) == (k > 0)  # the first: a new stream, parse's
            values = step.values[0] if got is step else got.packets[0].values
            assert (values[0], values[1], values[2]) == (10_000 * k, int(k == 2), 0.125 * k)
        assert step.peer == ctl.address and plant.last_peer_monotonic is not None
        assert plant.stats.rx_datagrams == 3 and plant.stats.rx_packets == 3
        assert plant.stats.rx_bytes == sum(len(a[1]) for a in seen)
        assert [a[4] for a in seen] == [True] * 3


@pytest.mark.parametrize("scenario", ["fig4-01-constant-heading",
                                      "fig4-17-waypoints-rectangle"])
def test_the_processes_take_their_steps_through_the_lean_path(tmp_path, scenario):
    """The plant's and the controller's lean paths expect what the other side sends (a
    heading-only set: ATTITUDE alone; with position: ATTITUDE + LOCAL_POSITION_NED): a
    shape that never matched would pass every other test (parse takes everything) and
    lose the lean step. The two sides in this process, on real Nodes and Links."""
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "bench"))
    from bench_step import _pair

    from auvlog.scenario import load_scenario
    from auvlog.sim.processes.launcher import prepare

    rec = load_scenario(scenario)
    run_dir, key = prepare(rec, tmp_path / "run", tmp_path, signing=True)
    plant, ctl = _pair(run_dir, rec, key)
    plink, clink = plant.node.link, ctl.node.link
    lean = {"plant": 0, "controller": 0}
    steps = 60
    try:
        for _ in range(steps):
            t_ms = plant.veh.t_ms
            plant.publish()
            dg = clink.recv(2.0, ctl.lean)
            lean["controller"] += dg is ctl.lean
            ctl.take(dg)
            control = None
            while control is None:
                dg = plink.recv(2.0, plant.lean)
                lean["plant"] += dg is plant.lean
                control = plant.command_in(dg, t_ms)
            plant.advance(control)
    finally:
        for node in (plant.node, ctl.node):
            node.close("completed", 0)
    # all but the first (a new stream) and those with a heartbeat riding along (1 Hz wall)
    assert lean["controller"] >= steps - 3 and lean["plant"] >= steps - 3, lean
    assert ctl.last_step == steps - 1 and plant.veh.step == steps
