"""The DBC + mapping as data, and the cantools codec built on them."""
import math
import pathlib

import cantools
import pytest
from hypothesis import given, settings, strategies as st

from hexo_can_bridge.protocol import (ChecksumError, DlcError, EncodeError, Protocol, RangeError,
                                      UnknownFrameError, crc8_sae_j1850)

CONFIG = pathlib.Path(__file__).resolve().parents[2] / "config"


@pytest.fixture(scope="module")
def proto():
    return Protocol.load(CONFIG / "hexo.dbc", CONFIG / "can_mapping.yaml")


def test_dbc_loads_strictly_with_units_comments_and_cycle_times():
    db = cantools.database.load_file(str(CONFIG / "hexo.dbc"), strict=True)
    assert len(db.messages) >= 20
    for m in db.messages:
        assert not m.is_extended_frame, m.name
        assert m.comment, f"{m.name} has no CM_ comment"
        assert m.cycle_time, f"{m.name} has no GenMsgCycleTime"
        for s in m.signals:
            assert s.byte_order == "little_endian", f"{m.name}.{s.name}"
            assert s.minimum is not None and s.maximum is not None, f"{m.name}.{s.name} has no range"
    ids = [m.frame_id for m in db.messages]
    assert len(ids) == len(set(ids))


def test_dbc_covers_the_hexo_hardware(proto):
    m = proto.mapping
    assert m.joint_names == ("left_hip", "left_knee", "right_hip", "right_knee")
    assert len(m.wrenches) == 3
    assert set(m.shoes) == {"left", "right"}
    # joints at 500 Hz (2 ms), as the issue asks
    for j in m.joints:
        assert proto.cycle_time(j.encoder.frame) == pytest.approx(0.002)
        assert proto.cycle_time(j.torque.frame) == pytest.approx(0.002)


def test_every_frame_and_signal_of_the_mapping_exists_in_the_dbc(proto):
    db = proto.db
    for group in proto.mapping.frame_groups():
        msg = db.get_message_by_name(group.frame)
        names = {s.name for s in msg.signals}
        assert set(group.fields.values()) <= names, group.path


def test_crc8_sae_j1850_check_value():
    # published check value of CRC-8/SAE-J1850 for the ASCII string "123456789"
    assert crc8_sae_j1850(b"123456789") == 0x4B
    assert crc8_sae_j1850(b"") == 0x00  # init 0xFF xor-out 0xFF on empty input


def _signal_values(draw, proto, name):
    spec = proto.spec(name)
    vals = {}
    for s in spec.message.signals:
        if s.name == proto.mapping.checksum_signal:
            continue
        if s.scale == 1 and s.offset == 0:
            vals[s.name] = draw(st.integers(int(s.minimum), int(s.maximum)))
        else:
            vals[s.name] = draw(st.floats(s.minimum, s.maximum, allow_nan=False))
    return vals


def _all_frame_names():
    return sorted(m.name for m in cantools.database.load_file(str(CONFIG / "hexo.dbc")).messages)


@settings(derandomize=True, max_examples=300, deadline=None)
@given(name=st.sampled_from(_all_frame_names()), data=st.data())
def test_encode_decode_round_trip_within_quantization(proto, name, data):
    vals = _signal_values(data.draw, proto, name)
    payload = proto.encode(name, vals)
    assert len(payload) == proto.spec(name).length
    decoded = proto.decode(proto.frame_id(name), payload)
    assert decoded.name == name
    for sig, v in vals.items():
        step = proto.signal_scale(name, sig)
        assert abs(decoded.values[sig] - v) <= step / 2 + 1e-9 * max(1.0, abs(v)), (sig, v, decoded.values[sig])


def test_counter_is_filled_and_wraps(proto):
    fid = proto.frame_id("SHOE_L")
    counters = [proto.decode(fid, proto.encode("SHOE_L", {"heel_force": 1.0, "forefoot_force": 2.0})).counter
                for _ in range(258)]
    assert counters[:3] == [0, 1, 2]
    assert counters[255:] == [255, 0, 1]


def test_command_crc_detects_a_flipped_bit_and_a_misrouted_id(proto):
    fid, data = proto.encode_command("left_knee", 0.5, -1.0, 0)
    assert proto.decode_command(fid, data)[:4] == ("left_knee", pytest.approx(0.5), pytest.approx(-1.0), 0)
    bad = bytearray(data)
    bad[0] ^= 0x01
    with pytest.raises(ChecksumError):
        proto.decode(fid, bytes(bad))
    other = proto.frame_id(proto.joint("right_knee").command.frame)  # same layout, other joint
    with pytest.raises(ChecksumError):
        proto.decode(other, data)


def test_decode_rejects_unknown_id_wrong_dlc_and_invalid_marker(proto):
    with pytest.raises(UnknownFrameError):
        proto.decode(0x7FF, b"\x00")
    fid, data = proto.encode_joint_sensors("left_hip", 0.1, 0.2, 3.0)[0]
    with pytest.raises(UnknownFrameError):
        proto.decode(fid, data, is_extended_id=True)
    with pytest.raises(DlcError):
        proto.decode(fid, data[:-1])
    with pytest.raises(DlcError):
        proto.decode(fid, data + b"\x00")
    invalid = b"\x00\x80" + data[2:]  # raw -32768 in the signed position signal = invalid marker
    with pytest.raises(RangeError):
        proto.decode(fid, invalid)


def test_encode_refuses_nan_out_of_range_and_unknown_names(proto):
    with pytest.raises(EncodeError, match="not finite"):
        proto.encode_command("left_hip", math.nan, 0.0)
    lo, hi = proto.signal_range(proto.joint("left_hip").command.frame, "ref_position")
    with pytest.raises(EncodeError):
        proto.encode_command("left_hip", hi + 0.01, 0.0)
    with pytest.raises(EncodeError, match="unknown joint"):
        proto.encode_command("left_ankle", 0.0, 0.0)
    with pytest.raises(EncodeError, match="not in"):
        proto.encode("NO_SUCH_FRAME", {})


def test_safe_stop_reason_by_name(proto):
    fid, data = proto.encode_safe_stop("REFERENCE_TIMEOUT")
    d = proto.decode(fid, data)
    assert proto.choice_name("HLC_SAFE_STOP", "reason", d.values["reason"]) == "REFERENCE_TIMEOUT"
    with pytest.raises(EncodeError, match="no value-table entry"):
        proto.encode_safe_stop("BECAUSE")
