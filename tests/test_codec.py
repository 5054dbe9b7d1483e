"""auvlog.codec packs and decodes exactly what pymavlink does, for every message it takes."""

from __future__ import annotations

import random
import struct

import pytest
from pymavlink.dialects.v20 import common as mav2

from auvlog import codec

KEY = bytes(range(32))


def _value(rng: random.Random, ftype: str) -> float | int:
    if ftype.startswith("float"):
        return struct.unpack("<f", struct.pack("<f", rng.uniform(-1e4, 1e4)))[0]
    if ftype.startswith("double"):
        return rng.uniform(-1e9, 1e9)
    bits = int("".join(c for c in ftype if c.isdigit()))
    if rng.random() < 0.3:
        return 0  # zeros at the end of a payload are dropped on the wire: exercise it
    if ftype.startswith("uint"):
        return rng.randrange(2**bits)
    return rng.randrange(-(2 ** (bits - 1)), 2 ** (bits - 1))


def _random_message(cls: type, rng: random.Random, zero: bool = False):
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    args = []
    for name, ftype in zip(cls.fieldnames, cls.fieldtypes, strict=True):
        def one(ftype: str = ftype) -> float | int:
            return 0 if zero else _value(rng, ftype)
        args.append([one() for _ in range(lengths[name])] if lengths[name] else one())
    return cls(*args)


def _mav(signed: bool) -> mav2.MAVLink:
    mav = mav2.MAVLink(None, srcSystem=7, srcComponent=42)
    mav.seq = 201
    if signed:
        mav.signing.secret_key = KEY
        mav.signing.link_id = 3
        mav.signing.sign_outgoing = True
        mav.signing.timestamp = 0x1234_5678_9A
    return mav


def test_it_covers_the_step_messages() -> None:
    ids = {mav2.MAVLINK_MSG_ID_ATTITUDE, mav2.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
           mav2.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS, mav2.MAVLINK_MSG_ID_HEARTBEAT,
           mav2.MAVLINK_MSG_ID_MISSION_ITEM_INT, mav2.MAVLINK_MSG_ID_MISSION_REQUEST_INT}
    assert ids <= set(codec.SPECS)
    # every message type without a string field, i.e. most of the dialect
    assert len(codec.SPECS) >= 0.8 * len(mav2.mavlink_map)


@pytest.mark.parametrize("signed", [False, True], ids=["unsigned", "signed"])
def test_every_message_packs_and_decodes_like_pymavlink(signed: bool) -> None:
    rng = random.Random(20261212)
    rx = mav2.MAVLink(None)
    checked = 0
    for spec in codec.SPECS.values():
        for zero in (False, True):  # an all-zero message keeps one payload byte
            msg = _random_message(spec.cls, rng, zero)
            ours, theirs = _mav(signed), _mav(signed)
            data = codec.pack(msg, ours)
            assert data == msg.pack(theirs), spec.cls.msgname
            assert ours.signing.timestamp == theirs.signing.timestamp
            assert ours.seq == theirs.seq == 201  # the caller advances it, as with pymavlink
            a, b = codec.decode(data, rx), rx.decode(bytearray(data))
            assert type(a) is type(b)
            assert a.to_dict() == b.to_dict(), spec.cls.msgname
            assert vars(a._header) == vars(b._header)
            assert a.get_srcSystem() == 7 and a.get_srcComponent() == 42
            checked += 1
    assert checked == 2 * len(codec.SPECS)


def test_bad_crc_raises_like_pymavlink() -> None:
    msg = mav2.MAVLink_attitude_message(1000, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6)
    data = bytearray(codec.pack(msg, _mav(False)))
    data[14] ^= 0x01  # one payload bit
    rx = mav2.MAVLink(None)
    with pytest.raises(mav2.MAVError, match="CRC"):
        codec.decode(bytes(data), rx)
    with pytest.raises(mav2.MAVError, match="CRC"):
        rx.decode(data)


def test_string_messages_and_mavlink1_go_through_pymavlink() -> None:
    msg = mav2.MAVLink_statustext_message(mav2.MAV_SEVERITY_INFO, b"mission complete", 0, 0)
    assert type(msg).id not in codec.SPECS  # (its "id" field hides the class id)
    data = codec.pack(msg, _mav(True))
    assert data == msg.pack(_mav(True))
    got = codec.decode(data, mav2.MAVLink(None))
    assert got.get_type() == "STATUSTEXT" and got.text == "mission complete"
    from pymavlink.dialects.v10 import common as mav1

    v1 = mav1.MAVLink_heartbeat_message(12, 0, 0, 0, 4, 3).pack(mav1.MAVLink(None, 9, 1))
    hb = codec.decode(v1, mav2.MAVLink(None))
    assert hb.get_type() == "HEARTBEAT" and hb.type == 12 and hb.get_srcSystem() == 9


def test_short_payload_from_another_sender_is_zero_padded() -> None:
    # A sender of an older dialect stops before the extension fields: they decode as 0.
    msg = mav2.MAVLink_hil_actuator_controls_message(5, [0.5] + [0.0] * 15, 0, 0)
    full = codec.pack(msg, _mav(False))
    assert full[1] < mav2.MAVLink_hil_actuator_controls_message.unpacker.size  # truncated
    got = codec.decode(full, mav2.MAVLink(None))
    assert got.controls == [0.5] + [0.0] * 15 and got.mode == 0 and got.flags == 0
