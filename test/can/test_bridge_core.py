"""BridgeCore on python-can's in-process virtual bus: frames in -> decoded samples, bad input counted."""
import math

import can
import pytest

from hexo_can_bridge.assembler import SetAssembler
from hexo_can_bridge.bus_io import BusIO
from hexo_can_bridge.core import BridgeCore

JOINTS = {"left_hip": (0.3512, -1.234, 12.5), "left_knee": (1.0101, 2.5, -3.21),
          "right_hip": (-0.2, 0.75, 40.0), "right_knee": (0.05, -0.3333, 0.0)}


def _drain(io, core, max_idle=2):
    idle = 0
    while idle < max_idle:
        m = io.recv(0.01)
        if m is None:
            idle += 1
            continue
        core.handle(m)


def _send(peer, frame_id, data, **kw):
    peer.send(can.Message(arbitration_id=frame_id, data=data, is_extended_id=kw.pop("ext", False), **kw))


@pytest.fixture
def bridge(proto, sink, channel, clock):
    io = BusIO("virtual", channel)
    assert io.open()
    core = BridgeCore(proto, sink, io.send, stale_timeout=0.05, watchdog_timeout=0.1, clock=clock)
    yield io, core
    io.close()


def test_joint_frames_become_one_joint_state_within_quantization(proto, peer, bridge, sink):
    io, core = bridge
    for name, (p, v, e) in JOINTS.items():
        for fid, data in proto.encode_joint_sensors(name, p, v, e):
            _send(peer, fid, data)
    _drain(io, core)
    assert len(sink.joint_states) == 1
    js = sink.joint_states[0]
    assert js.name == tuple(JOINTS)
    for i, (p, v, e) in enumerate(JOINTS.values()):
        # DBC steps: position 1e-4 rad, velocity 1e-3 rad/s, torque 0.01 Nm -> error <= half a step
        assert abs(js.position[i] - p) <= 0.5e-4 + 1e-12
        assert abs(js.velocity[i] - v) <= 0.5e-3 + 1e-12
        assert abs(js.effort[i] - e) <= 0.5e-2 + 1e-12
    assert sum(core.health.errors.values()) == 0


def test_imu_wrench_shoes_and_status(proto, peer, bridge, sink):
    io, core = bridge
    for name, vals in [("IMU_ACC", dict(acc_x=0.1, acc_y=-9.81, acc_z=1.5)),
                       ("IMU_GYRO", dict(gyro_x=0.01, gyro_y=-2.0, gyro_z=0.5)),
                       ("IMU_QUAT", dict(quat_w=0.7071, quat_x=0.0, quat_y=0.7071, quat_z=0.0)),
                       ("FTS2_FORCE", dict(force_x=10.0, force_y=-20.0, force_z=300.0)),
                       ("FTS2_TORQUE", dict(torque_x=1.0, torque_y=-2.0, torque_z=0.25)),
                       ("SHOE_R", dict(heel_force=512.3, forefoot_force=12.0)),
                       ("EXO_STATUS", dict(mode=1, enabled_lh=1, enabled_lk=1, enabled_rh=0, enabled_rk=1,
                                           fault_lh=0, fault_lk=0, fault_rh=1, fault_rk=0,
                                           battery_voltage=47.5, temperature=38, command_timeouts=2)),
                       ("EXO_FAULT", dict(fault_code=2, joint=2))]:
        _send(peer, proto.frame_id(name), proto.encode(name, vals))
    _drain(io, core)
    (imu,) = sink.imus
    assert imu.linear_acceleration == pytest.approx((0.1, -9.81, 1.5), abs=0.001)
    assert imu.angular_velocity == pytest.approx((0.01, -2.0, 0.5), abs=0.0005)
    assert imu.orientation == pytest.approx((0.0, 0.7071, 0.0, 0.7071), abs=2 ** -15)  # ROS order x,y,z,w
    (w,) = sink.wrenches
    assert w.index == 1 and w.force == pytest.approx((10, -20, 300), abs=0.025)
    assert w.torque == pytest.approx((1, -2, 0.25), abs=0.0025)
    (shoe,) = sink.shoe
    assert shoe.right[:2] == pytest.approx((512.3, 12.0), abs=0.05) and shoe.left[2] is None
    st = sink.statuses[-1]
    assert st.mode_name == "ZERO_FORCE" and st.joint_enabled == [True, True, False, True]
    assert st.joint_fault == [False, False, True, False] and st.battery_voltage == pytest.approx(47.5)
    assert st.fault_name == "ENCODER_FAULT" and st.fault_joint == "right_hip"


def test_malformed_frames_are_counted_and_nothing_is_published(proto, peer, bridge, sink):
    io, core = bridge
    enc_id, enc = proto.encode_joint_sensors("left_hip", 0.1, 0.2, 0.3)[0]
    _send(peer, 0x7FF, b"\x01\x02")  # unknown ID
    _send(peer, enc_id, enc, ext=True)  # right number, extended ID: not ours
    _send(peer, enc_id, enc[:-1])  # wrong DLC
    _send(peer, enc_id, enc + b"\x00")  # wrong DLC
    _send(peer, enc_id, b"\x00\x80" + enc[2:])  # invalid marker -32768
    shoe_id = proto.frame_id("SHOE_L")
    _send(peer, shoe_id, b"\xff\xff\x00\x00\x00")  # 6553.5 N > DBC max 6553.4: invalid
    _send(peer, 0x20000004, b"\x00\x10" + bytes(6), is_error_frame=True, ext=True)  # error passive
    _send(peer, enc_id, b"", is_remote_frame=True, dlc=5)
    _drain(io, core)
    assert sink.count() == 0
    e = core.health.errors
    assert e["unknown_id"] == 2 and e["wrong_dlc"] == 2 and e["out_of_range"] == 2
    assert core.health.unknown_ids["0x7FF"] == 1 and core.health.error_frames == 1
    assert core.health.bus_state == "passive" and core.health.remote_frames == 1
    bus = core.diagnostics(io.info())[0]
    assert bus.level >= 1 and dict(bus.values)["unknown_ids"] == f"0x{enc_id:08X}x:1, 0x7FF:1"


def test_joint_state_needs_every_joint_and_a_lost_joint_stops_it(proto, peer, bridge, sink):
    io, core = bridge
    for _ in range(3):  # three cycles without the right knee torque frame
        for name, (p, v, e) in JOINTS.items():
            for fid, data in proto.encode_joint_sensors(name, p, v, e):
                if fid != proto.frame_id("JOINT_TRQ_RK"):
                    _send(peer, fid, data)
    _drain(io, core)
    assert sink.joint_states == []
    fid, data = proto.encode_joint_sensors("right_knee", 0.0, 0.0, 7.0)[1]
    _send(peer, fid, data)
    _drain(io, core)
    assert len(sink.joint_states) == 1 and sink.joint_states[0].effort[3] == pytest.approx(7.0)


def test_set_assembler_rule():
    asm = SetAssembler("abc")
    assert asm.update("a", 1) is None and asm.update("a", 2) is None  # overwrite, not a new set
    assert asm.update("b", 3) is None
    assert asm.update("c", 4) == [2, 3, 4]
    assert asm.overwrites == 1 and asm.update("c", 5) is None  # a new set starts empty


def test_stale_detection(proto, peer, bridge, clock):
    io, core = bridge
    clock.advance(0.01)
    assert core.health.stale_frames() == []  # just started
    clock.advance(0.05)
    assert "JOINT_ENC_LH" in core.health.stale_frames()  # never received
    assert "EXO_FAULT" not in core.health.stale_frames()  # event frames are not expected
    for fid, data in proto.encode_joint_sensors("left_hip", 0.0, 0.0, 0.0):
        _send(peer, fid, data)
    _drain(io, core)
    assert "JOINT_ENC_LH" not in core.health.stale_frames()
    clock.advance(0.049)
    assert "JOINT_ENC_LH" not in core.health.stale_frames()
    clock.advance(0.002)
    stale = core.health.stale_frames()
    assert "JOINT_ENC_LH" in stale and "JOINT_TRQ_LH" in stale
    frame_diag = {d.name: d for d in core.diagnostics(io.info())}["hexo_can_bridge: frame JOINT_ENC_LH"]
    assert frame_diag.level == 3 and frame_diag.message == "stale"


def test_counter_gaps_and_repeats_are_counted(proto, peer, bridge):
    io, core = bridge
    name = "SHOE_L"
    for c in (0, 1, 4, 4, 5):  # 2 lost (2, 3), one repeat
        _send(peer, proto.frame_id(name), proto.encode(name, dict(heel_force=1, forefoot_force=1, counter=c)))
    _drain(io, core)
    st = core.health.frames[name]
    assert (st.count, st.lost, st.repeated) == (5, 2, 1)


def _commands(proto, peer):
    out = []
    while (m := peer.recv(0.01)) is not None:
        out.append((proto.spec_by_id(m.arbitration_id).name, proto.decode_message(m)))
    return out


def _feed_sensors(proto, core, pos, now):
    for i, name in enumerate(JOINTS):
        for fid, data in proto.encode_joint_sensors(name, pos[i], 0.0, 0.0):
            core.handle(can.Message(arbitration_id=fid, data=data, is_extended_id=False), now=now)


def test_commands_on_the_bus_after_reset_then_latched_safe_stop_after_timeout(proto, peer, bridge, clock):
    """(Unit tests of every cause: test_command_path.py.) Here: the frames on a real python-can bus."""
    io, core = bridge
    names = list(JOINTS)[::-1]  # order is free
    sensor_proto = type(proto).load()
    assert core.tick() == "SAFE_STOP"  # starts stopped ...
    (ss,) = _commands(proto, peer)
    assert proto.choice_name("HLC_SAFE_STOP", "reason", ss[1].values["reason"]) == "STARTUP"
    target = [0.4, 0.3, 0.2, 0.1]  # mapping order of names[::-1] positions below
    for _ in range(4):
        clock.advance(0.005)
        _feed_sensors(sensor_proto, core, target, clock())
        assert core.on_reference(names, target[::-1], [0.0] * 4, 0, now=clock(), stamp=clock())
        core.tick()
    assert core.operator_reset()[0]  # ... until the operator resets it
    clock.advance(0.005)
    _feed_sensors(sensor_proto, core, target, clock())
    assert core.tick() == "ACTIVE"
    sent = dict(_commands(proto, peer)[-4:])
    assert set(sent) == {"HLC_CMD_LH", "HLC_CMD_LK", "HLC_CMD_RH", "HLC_CMD_RK"}
    # the envelope starts at the measured positions, which equal the reference here
    assert sent["HLC_CMD_LH"].values["ref_position"] == pytest.approx(0.4)
    assert sent["HLC_CMD_RK"].values["ref_velocity"] == pytest.approx(0.0)
    for _ in range(25):  # references stop, sensors continue
        clock.advance(0.005)
        _feed_sensors(sensor_proto, core, target, clock())
        core.tick()
    assert core.watchdog.state == "SAFE_STOP"
    ss = [d for n, d in _commands(proto, peer) if n == "HLC_SAFE_STOP"]
    assert proto.choice_name("HLC_SAFE_STOP", "reason", ss[0].values["reason"]) == "REFERENCE_TIMEOUT"


def test_bad_status_is_invalid(proto, bridge):
    io, core = bridge
    assert not core.on_reference(list(JOINTS), [0.0] * 4, [0.0] * 4, 7)
    assert core.watchdog.invalid["status"] == 1


def test_bus_off_error_frame_is_an_error_until_traffic_resumes(proto, peer, bridge, sink):
    io, core = bridge
    _send(peer, 0x20000040, bytes(8), is_error_frame=True, ext=True)  # CAN_ERR_BUSOFF
    _drain(io, core)
    assert core.health.bus_state == "bus_off"
    bus = core.diagnostics(io.info())[0]
    assert bus.level == 2 and "bus-off" in bus.message
    fid, data = proto.encode_joint_sensors("left_hip", 0.0, 0.0, 0.0)[0]
    _send(peer, fid, data)
    _drain(io, core)
    assert core.health.bus_state == "active"


from hypothesis import given, settings, strategies as st  # noqa: E402

from hexo_can_bridge.protocol import Protocol  # noqa: E402

_PROTO = Protocol.load()  # the shipped config (source tree or installed share)


@settings(derandomize=True, max_examples=400, deadline=None)
@given(frames=st.lists(st.tuples(st.sampled_from([0x110, 0x111, 0x112, 0x113, 0x120, 0x121, 0x122, 0x123,
                                                  0x130, 0x131, 0x132, 0x150, 0x200, 0x7FF, 0x000]),
                                 st.binary(min_size=0, max_size=8)), max_size=40))
def test_arbitrary_payloads_never_crash_and_never_publish_out_of_range(frames):
    proto = _PROTO

    class Sink:
        joint_states = []
        joint_state = joint_states.append
        imu = wrench = shoes = status = staticmethod(lambda s: None)

    sink = Sink()
    core = BridgeCore(proto, sink, lambda i, d: True)
    for fid, data in frames:
        core.handle(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
    handled = sum(core.health.frames[n].count for n in core.health.frames) + sum(core.health.errors.values())
    assert handled == len(frames)
    for js in sink.joint_states:
        for i, j in enumerate(proto.mapping.joints):
            lo, hi = proto.signal_range(j.encoder.frame, "position")
            assert lo <= js.position[i] <= hi and all(map(math.isfinite, js.position + js.velocity + js.effort))
