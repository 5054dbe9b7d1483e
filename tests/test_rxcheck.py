"""The receive checks of auvlog.rxcheck on exact bytes: each CRC byte counts on its own.

Pure byte strings into ``RxChecker.parse`` (the socket is not what is tested here; the
link tests over real UDP are tests/test_link.py). MAVLink 2 packets of a type
auvlog.codec unpacks itself take the fast path; MAVLink 1 packets go to pymavlink.
"""

from __future__ import annotations

import threading

import pytest
from pymavlink.dialects.v10 import common as mavlink1

from auvlog.codec import SPECS
from auvlog.rxcheck import NEW_STREAM_MAX_AGE, LinkStats, RxChecker, mavlink2, signing_timestamp_now

KEY = bytes(range(32))


def _checker() -> tuple[RxChecker, LinkStats]:
    stats = LinkStats()
    return RxChecker(None, mavlink2.MAVLink(None, srcSystem=1, srcComponent=1), stats), stats


def _v2_attitude() -> bytes:
    msg = mavlink2.MAVLink_attitude_message(7, 0.1, -0.2, 0.5, 0.0, 0.0, 0.1)
    return msg.pack(mavlink2.MAVLink(None, srcSystem=2, srcComponent=1))


def _v1_attitude() -> bytes:
    msg = mavlink1.MAVLink_attitude_message(7, 0.1, -0.2, 0.5, 0.0, 0.0, 0.1)
    return msg.pack(mavlink1.MAVLink(None, srcSystem=2, srcComponent=1))


def _flip(pkt: bytes, index: int) -> bytes:
    b = bytearray(pkt)
    b[index] ^= 0x01  # one bit: the smallest corruption the CRC must see
    return bytes(b)


def test_the_framing_scan_ends_on_every_kind_of_datagram():
    """A scan of the datagram that stops advancing (a resync onto the byte it is on, a
    ``continue`` where the scan must stop) hangs every test that meets it, instead of
    failing one. So the cases of this module run first (this test is the file's first:
    with ``pytest -x`` it fails before any test that would hang), on a thread, against a
    generous 10 s deadline for what takes microseconds."""
    datagrams = [_v2_attitude(), _v1_attitude(), *(d for d, _, _ in _UNFRAMED.values())]
    done: list[int] = []

    def scan() -> None:
        for data in datagrams:
            _checker()[0].parse(data)
            done.append(1)

    t = threading.Thread(target=scan, daemon=True)  # a hung scan must not hold pytest
    t.start()
    t.join(10.0)
    assert len(done) == len(datagrams), f"parse did not end on datagram {len(done)}"


@pytest.mark.parametrize("make", [_v2_attitude, _v1_attitude], ids=["v2-fast", "v1-pymavlink"])
@pytest.mark.parametrize("which", ["low", "high"])
def test_a_corrupted_crc_byte_is_rejected_whichever_byte(make, which):
    """The CRC is the packet's last two bytes (low, high; unsigned packets): a checker that
    compared one byte only would accept the other's corruption."""
    pkt = make()
    if make is _v2_attitude:
        assert (pkt[7] | pkt[8] << 8 | pkt[9] << 16) in SPECS  # the fast path is taken
    checker, stats = _checker()
    assert len(checker.parse(pkt)) == 1 and stats.bad_crc == 0  # intact: accepted
    bad = _flip(pkt, len(pkt) - 2 if which == "low" else len(pkt) - 1)
    assert checker.parse(bad) == []
    assert stats.bad_crc == 1 and checker.reason == "bad_crc"
    assert stats.parse_errors == 0 and stats.unknown_msgid == 0


def test_a_payload_bit_is_a_crc_failure_not_a_packet():
    checker, stats = _checker()
    pkt = _v2_attitude()
    assert checker.parse(_flip(pkt, 12)) == []  # a payload byte
    assert stats.bad_crc == 1


def _v1(msgid: int, payload: bytes = b"\x01\x02\x03") -> bytes:
    """A MAVLink 1 frame (header, payload, a CRC of zeros) for the slow path."""
    return bytes([0xFE, len(payload), 5, 2, 1, msgid]) + payload + b"\x00\x00"


def test_an_unknown_message_id_counts_as_unknown_not_as_a_parse_error():
    checker, stats = _checker()
    assert checker.parse(_v1(199)) == []  # no such id in common.xml: pymavlink's unknown
    assert checker.reason == "unknown_msgid"
    assert (stats.unknown_msgid, stats.parse_errors, stats.bad_crc) == (1, 0, 0)
    assert checker.parse(_v1(199)) == [] and stats.unknown_msgid == 2


@pytest.mark.parametrize("error", [mavlink2.MAVError("Bad message of type X"),
                                   ValueError("pymavlink internals"),
                                   mavlink2.MAVError("invalid MAVLink CRC in msgID 0")])
def test_whatever_pymavlink_raises_on_the_slow_path_is_one_counted_rejection(error):
    """pymavlink's decode raising (a CRC error, another MAVError, or any exception of its
    internals on hostile bytes): never propagated, one count in the right counter per
    packet, and the reason names it."""
    checker, stats = _checker()

    def raising(_pkt):
        raise error

    checker._rx.decode = raising  # the slow path's decoder, pymavlink's MAVLink.decode
    for k in (1, 2):
        assert checker.parse(_v1(0)) == []
        crc = "CRC" in str(error)
        assert checker.reason == ("bad_crc" if crc else "parse_errors")
        assert (stats.bad_crc, stats.parse_errors) == ((k, 0) if crc else (0, k))
        assert stats.unknown_msgid == 0


def _v2_attitude_seq(seq: int) -> bytes:
    mav = mavlink2.MAVLink(None, srcSystem=2, srcComponent=1)
    mav.seq = seq
    return mavlink2.MAVLink_attitude_message(seq, 0.1, -0.2, 0.5, 0.0, 0.0, 0.1).pack(mav)


# Each datagram holds one run of bytes that frames as no packet (two in the last), at the place
# each branch of RxChecker._frames handles: that run is one parse error, and the whole
# packets around it pass (none lost by a stop or a skip past the next marker).
_ONE, _TWO = _v2_attitude_seq(0), _v2_attitude_seq(1)
_UNFRAMED = {
    "garbage before a packet": (b"\x00\x01\x02" + _ONE, 1, 1),
    "garbage between packets": (_ONE + b"\x55\x55" + _TWO, 2, 1),
    # a V2 marker whose "incompat flags" (the real packet's length, 28) are not ours:
    # the resync must look again from the byte after it, where the packet starts
    "a marker with bad flags right before a packet": (b"\xfd" + _ONE, 1, 1),
    "a V2 marker and 2 bytes at the end": (_ONE + b"\xfd\x05", 1, 1),
    "a V1 marker alone at the end": (_ONE + b"\xfe", 1, 1),
    "a truncated packet at the end": (_ONE + _TWO[:-1], 1, 1),
    # the bad-flags marker is one run; the scan resumes after it and the lone marker
    # 2 bytes on is another (a check of "3 bytes left" as "<= 3" would stop at the first)
    "a marker with bad flags, then a lone marker at the end": (_ONE + b"\xfd\x05\xfd", 1, 2),
}


@pytest.mark.parametrize("name", list(_UNFRAMED))
def test_each_run_of_unframed_bytes_is_one_parse_error_and_the_packets_around_it_pass(name):
    data, whole, runs = _UNFRAMED[name]  # runs: parse errors per datagram
    checker, stats = _checker()
    for k in (1, 2):  # the count adds one per run, never resets or doubles
        got = checker.parse(data)
        assert [p.values[0] for p in got] == [0, 1][:whole]  # time_boot_ms = seq here
        assert stats.parse_errors == k * runs
        assert stats.bad_crc == stats.unknown_msgid == 0


def _signer(ts: int, link_id: int = 0, seq: int = 0) -> mavlink2.MAVLink:
    """A sender (2, 1) signing with KEY: its next packet carries timestamp ts."""
    mav = mavlink2.MAVLink(None, srcSystem=2, srcComponent=1)
    mav.signing.secret_key, mav.signing.sign_outgoing = KEY, True
    mav.signing.link_id, mav.signing.timestamp, mav.seq = link_id, ts, seq
    return mav


def _att(mav: mavlink2.MAVLink, t: int = 7) -> bytes:
    return mavlink2.MAVLink_attitude_message(t, 0.1, -0.2, 0.5, 0.0, 0.0, 0.1).pack(mav)


def _signed_checker(local_ts: int) -> tuple[RxChecker, LinkStats, mavlink2.MAVLink]:
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    mav.signing.timestamp = local_ts
    stats = LinkStats()
    return RxChecker(KEY, mav, stats), stats, mav


def test_the_replay_window_at_its_edges_and_the_timestamps_it_keeps():
    """A new stream passes at exactly NEW_STREAM_MAX_AGE behind the local signing time and
    is a replay one unit older; a known stream must advance by at least one unit; the
    local time follows an accepted timestamp ahead of it. The local time is set a day
    ahead of the wall clock, so that the clock plays no part (the edge is exact)."""
    local = signing_timestamp_now() + 100_000 * 86_400
    checker, stats, mav = _signed_checker(local)
    edge = local - NEW_STREAM_MAX_AGE
    old = _att(_signer(edge - 1, link_id=1))
    assert checker.parse(old) == [] and checker.reason == "replayed"
    assert stats.replayed == 1 and (1, 2, 1) not in checker._streams
    [p] = checker.parse(_att(_signer(edge)))
    assert p.signed and p.link_id == 0 and checker._streams[(0, 2, 1)] == edge
    assert mav.signing.timestamp == local  # behind the local time: it stays
    # the same timestamp again (other content, next seq): a replay; one unit later: not
    assert checker.parse(_att(_signer(edge, seq=1), t=8)) == []
    assert checker.reason == "replayed" and stats.replayed == 2
    assert len(checker.parse(_att(_signer(edge + 1, seq=1), t=8))) == 1
    assert checker._streams[(0, 2, 1)] == edge + 1
    [p] = checker.parse(_att(_signer(local + 5, seq=2), t=9))  # ahead of the local time
    assert mav.signing.timestamp == local + 5 and checker._streams[(0, 2, 1)] == local + 5
    assert (stats.rx_packets, stats.replayed, stats.bad_signature) == (3, 2, 0)


def test_with_signing_on_every_unsigned_packet_is_unsigned_rejected_by_name():
    """MAVLink 1 (no signature at all; its byte 2 is the sequence, odd or even) and an
    unsigned MAVLink 2 packet: counted unsigned_rejected, never bad_signature."""
    checker, stats, _ = _signed_checker(signing_timestamp_now())
    v1 = mavlink1.MAVLink(None, srcSystem=2, srcComponent=1)
    for k, seq in enumerate((0, 1, 2, 3), start=1):
        v1.seq = seq
        pkt = mavlink1.MAVLink_attitude_message(7, 0.1, -0.2, 0.5, 0.0, 0.0, 0.1).pack(v1)
        assert pkt[2] == seq and checker.parse(pkt) == []
        assert checker.reason == "unsigned_rejected" and stats.unsigned_rejected == k
    assert checker.parse(_v2_attitude()) == [] and checker.reason == "unsigned_rejected"
    assert (stats.unsigned_rejected, stats.bad_signature) == (5, 0)
    bad = bytearray(_att(_signer(signing_timestamp_now())))
    bad[-1] ^= 0x01
    assert checker.parse(bytes(bad)) == [] and checker.reason == "bad_signature"
    assert (stats.unsigned_rejected, stats.bad_signature) == (5, 1)


def test_a_signed_packet_of_the_slow_path_is_marked_signed_with_its_link_id():
    """STATUSTEXT (a string field) is decoded by pymavlink: its message object carries the
    signature's verdict and link id, as the fast path's Packet does."""
    checker, _, _ = _signed_checker(signing_timestamp_now())
    pkt = mavlink2.MAVLink_statustext_message(6, b"hello").pack(
        _signer(signing_timestamp_now(), link_id=3))
    assert (pkt[7] | pkt[8] << 8 | pkt[9] << 16) not in SPECS  # the slow path is taken
    [p] = checker.parse(pkt)
    assert p.signed and p.link_id == 3
    assert p.message().get_signed() and p.message().get_link_id() == 3


# Sender (2, 1)'s sequence numbers, one packet per datagram, and the (lost_by_sequence,
# duplicates) counted by hand from LinkStats' rules: a forward jump by g + 1 loses g, a
# late packet within 128 that fills a gap takes its loss back, a packet at or behind the
# last (at most 127 behind) that fills none is a duplicate, RESYNC_AFTER (8) of those in a
# row re-synchronise the sender (their duplicates taken back).
_SEQUENCES = {
    # 254, 255, 0 lost across the wrap; 254 and 0 come late; 1 again is a duplicate
    "late fills across the wrap": ([252, 253, 1, 254, 0, 1], 1, 1),
    "a late fill of a recent gap": ([100, 103, 101], 1, 0),
    # 129 after 0 is 127 behind it (gap 128), not 128 ahead: a duplicate, nothing lost
    "a jump of 129 is a packet 127 behind": ([0, 129], 0, 1),
    # 8 in a row re-synchronise (0 duplicates); 7 more are duplicates; 53 then loses 51, 52
    "a restart, then 7 duplicates, then a jump": ([50] + [50] * 8 + [50] * 7 + [53], 2, 7),
    # the late 11 ends the run of duplicates: the 7 after it are not an 8-long run
    "a late fill ends a run of duplicates": ([10, 13, 13, 11] + [13] * 7, 1, 8),
    # 1 lost; once 128 behind it is lost for good, so after the wrap 1 again (in order,
    # then once more) is a duplicate, not a late fill
    "a gap 128 behind is lost for good": ([0, *range(2, 256), 0, 1, 1], 1, 1),
}


@pytest.mark.parametrize("name", list(_SEQUENCES))
def test_loss_and_duplicates_are_the_hand_count(name):
    seqs, lost, dups = _SEQUENCES[name]
    checker, stats = _checker()
    for s in seqs:
        assert len(checker.parse(_v2_attitude_seq(s))) == 1
    assert (stats.lost_by_sequence, stats.duplicates) == (lost, dups)
    assert stats.rx_packets == len(seqs)
