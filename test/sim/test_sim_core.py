"""SimCore on python-can's in-process virtual bus: DBC rates, decoding, commands, safe stop, faults.

(The same over a real SocketCAN vcan0 is the vcan group's job; these are unit tests.)
"""
import itertools
import pathlib

import can
import cantools
import numpy as np
import pytest

from hexo_can_bridge.protocol import Protocol
from hexo_sim_node.exoskeleton import FAULTS, MODES
from hexo_sim_node.fast_codec import SensorEncoder
from hexo_sim_node.sim_core import SimCore
from hexo_sim_node.wearer import JOINTS

CONFIG = pathlib.Path(__file__).resolve().parents[2] / "config"
_channels = itertools.count()


@pytest.fixture
def buses():
    ch = f"hexo-sim-test-{next(_channels)}"
    sim_bus, hlc = can.Bus(interface="virtual", channel=ch), can.Bus(interface="virtual", channel=ch)
    yield sim_bus, hlc
    sim_bus.shutdown()
    hlc.shutdown()


def _proto():
    return Protocol.load(CONFIG / "hexo.dbc", CONFIG / "can_mapping.yaml")


def _drain(bus):
    out = []
    while (m := bus.recv(timeout=0.0)) is not None:
        out.append(m)
    return out


def test_frames_are_sent_at_their_dbc_rates(buses):
    sim_bus, hlc = buses
    sim = SimCore("train_1", seed=1, bus=sim_bus, protocol=_proto())
    sim.run_for(1.0)
    got = {}
    for m in _drain(hlc):
        got[m.arbitration_id] = got.get(m.arbitration_id, 0) + 1
    # independent reference: the DBC read by cantools directly
    db = cantools.database.load_file(str(CONFIG / "hexo.dbc"))
    periodic = [m for m in db.messages if "HLC" not in m.senders and m.cycle_time and m.send_type != "CyclicIfActive"]
    assert len(periodic) >= 20
    for m in periodic:
        assert got.get(m.frame_id, 0) == 1000 // m.cycle_time, m.name
    fault_id = db.get_message_by_name("EXO_FAULT").frame_id
    assert fault_id not in got  # no fault, no fault frame
    assert not set(got) - {m.frame_id for m in periodic}


def test_every_frame_decodes_and_carries_the_truth_within_quantization():
    ch = f"hexo-sim-test-{next(_channels)}"
    # preserve_timestamps: frames keep the simulation time, so each one is matched to its truth
    sim_bus = can.Bus(interface="virtual", channel=ch, preserve_timestamps=True)
    hlc = can.Bus(interface="virtual", channel=ch)
    try:
        proto = _proto()
        sim = SimCore("new_short_light", seed=2, bus=sim_bus, protocol=_proto())
        truth_at = {}
        sim.run_for(0.5, on_tick=lambda s, sent: truth_at.__setitem__(s.tick, s.truth))
        msgs = _drain(hlc)
    finally:
        sim_bus.shutdown()
        hlc.shutdown()
    assert len(msgs) == sum(sim.frame_counts.values()) > 2000
    q = proto.signal_scale("JOINT_ENC_LH", "position")
    enc = ["JOINT_ENC_LH", "JOINT_ENC_LK", "JOINT_ENC_RH", "JOINT_ENC_RK"]
    checked = 0
    for m in msgs:
        d = proto.decode_message(m)  # raises on any malformed frame
        tr = truth_at[int(round(m.timestamp / sim.dt))]
        if d.name in enc:
            j = enc.index(d.name)
            assert abs(d.values["position"] - tr.joints.measured_position[j]) <= q / 2 + 1e-12
            assert abs(d.values["position"] - tr.wearer.position[j]) <= q / 2 + sim.exo.params.encoder_resolution[j]
            checked += 1
        elif d.name == "SHOE_L":
            # the run's calibration error (gain, offset per sensor) plus 2 N noise, clipped at 0
            expected = np.maximum(0.0, tr.shoe_forces[0] * sim._shoe_gain[0] + sim._shoe_offset[0])
            got = np.array([d.values["heel_force"], d.values["forefoot_force"]])
            np.testing.assert_allclose(got, expected, atol=0.1 + 6 * sim.exo.params.noise["shoe_n"])
        elif d.name == "IMU_QUAT":
            got = np.array([d.values[k] for k in ("quat_w", "quat_x", "quat_y", "quat_z")])
            np.testing.assert_allclose(got, tr.imu.quaternion, atol=2 ** -15 + 1e-12)
    assert checked == 4 * 250


def test_command_frames_are_decoded_and_torque_is_stiffness_times_mismatch(buses):
    sim_bus, hlc = buses
    proto = _proto()
    sim = SimCore("train_2", seed=3, bus=sim_bus, protocol=_proto(), noise_scale=0.0)
    sim.run_for(0.2)  # past INIT
    _drain(hlc)
    k, dmp = sim.exo.params.stiffness, sim.exo.params.damping
    ref = {}
    checked = 0
    for i in range(100):
        if i % 5 == 0:  # references at 200 Hz like the bridge: wearer + an offset
            st = sim.wearer.state(sim.t)
            for j, name in enumerate(JOINTS):
                pos, vel = st.position[j] + 0.05 * (j + 1), st.velocity[j] - 0.2
                fid, data = proto.encode_command(name, pos, vel)
                hlc.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
                ref[j] = (round(pos, 4), round(vel, 3))  # what the frame can carry
        for m in sim.step():
            d = proto.decode_message(m)
            if d.name.startswith("JOINT_TRQ_") and ref:
                j = ["JOINT_TRQ_LH", "JOINT_TRQ_LK", "JOINT_TRQ_RH", "JOINT_TRQ_RK"].index(d.name)
                w = sim.truth.wearer
                expected = k[j] * (ref[j][0] - w.position[j]) + dmp[j] * (ref[j][1] - w.velocity[j])
                # bias is scaled by noise_scale too, so only the torque frame's 0.01 Nm step remains
                assert d.values["torque"] == pytest.approx(expected, abs=0.005 + 1e-9)
                checked += 1
    assert checked > 150 and sim.rx_counts["command"] == 80


def test_safe_stop_frame_stops_the_motors_and_status_reports_it(buses):
    sim_bus, hlc = buses
    proto = _proto()
    sim = SimCore("train_3", seed=4, bus=sim_bus, protocol=_proto(), noise_scale=0.0)
    sim.run_for(0.2)
    for name in JOINTS:
        fid, data = proto.encode_command(name, 1.0, 0.0)
        hlc.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
    sim.run_for(0.01)
    assert np.all(sim.truth.joints.torque != 0)
    fid, data = proto.encode_safe_stop("REFERENCE_TIMEOUT")
    hlc.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
    _drain(hlc)
    sim.run_for(0.2)
    status = [proto.decode_message(m) for m in _drain(hlc)]
    modes = [d.values["mode"] for d in status if d.name == "EXO_STATUS"]
    beats = [d.values["state"] for d in status if d.name == "EXO_HEARTBEAT"]
    torques = [d.values["torque"] for d in status if d.name.startswith("JOINT_TRQ_")]
    assert modes and set(modes) == {MODES["SAFE_STOP"]} and set(beats) == {MODES["SAFE_STOP"]}
    assert all(t == 0.0 for t in torques)
    enabled = [d.values["enabled_lh"] for d in status if d.name == "EXO_STATUS"]
    assert set(enabled) == {0}
    sim.exo.operator_reset()
    sim.run_for(0.2)
    assert sim.exo.state == MODES["ZERO_FORCE"]


def test_corrupted_command_is_rejected_and_reported_never_used(buses):
    sim_bus, hlc = buses
    proto = _proto()
    sim = SimCore("train_1", seed=5, bus=sim_bus, protocol=_proto(), noise_scale=0.0)
    sim.run_for(0.2)
    fid, data = proto.encode_command("left_knee", 0.8, 0.0)
    bad = bytearray(data)
    bad[0] ^= 0x01  # flip a position bit: the CRC no longer matches
    hlc.send(can.Message(arbitration_id=fid, data=bytes(bad), is_extended_id=False))
    hlc.send(can.Message(arbitration_id=fid, data=data[:3], is_extended_id=False))  # wrong DLC
    _drain(hlc)
    sim.run_for(0.25)
    assert sim.rx_counts["rejected"] == 2 and sim.rx_counts["command"] == 0
    assert np.isnan(sim.truth.joints.reference[1]) and sim.truth.joints.torque[1] == 0
    faults = [proto.decode_message(m) for m in _drain(hlc) if m.arbitration_id == proto.frame_id("EXO_FAULT")]
    # on the event and then every 100 ms while active
    assert 2 <= len(faults) <= 4
    assert {(d.values["fault_code"], d.values["joint"]) for d in faults} == {(FAULTS["COMMAND_CRC"], 1)}


def test_same_seed_same_bytes():
    a = SimCore("new_older_unstable", seed=9, protocol=_proto())
    b = SimCore("new_older_unstable", seed=9, protocol=_proto())
    c = SimCore("new_older_unstable", seed=10, protocol=_proto())
    fa, fb, fc = [], [], []
    for _ in range(300):
        fa += [bytes(m.data) for m in a.step()]
        fb += [bytes(m.data) for m in b.step()]
        fc += [bytes(m.data) for m in c.step()]
    assert fa == fb and fa != fc


def test_noise_does_not_change_the_walk():
    a = SimCore("train_2", seed=1, protocol=_proto(), noise_scale=1.0)
    b = SimCore("train_2", seed=1, protocol=_proto(), noise_scale=0.0)
    a.run_for(0.3)
    b.run_for(0.3)
    np.testing.assert_array_equal(a.truth.wearer.position, b.truth.wearer.position)
    assert a.events == b.events


def test_fast_encoder_is_byte_identical_to_the_shared_codec():
    proto_a, proto_b = _proto(), _proto()
    fast = SensorEncoder(proto_a)
    rng = np.random.default_rng(0)
    assert len(fast._packers) >= 20  # the struct fast path is really exercised
    for spec in proto_b.frames:
        for i in range(40):
            vals = {}
            for s in spec.message.signals:
                if s.name in (proto_b.mapping.counter_signal, proto_b.mapping.checksum_signal):
                    continue
                x = rng.uniform(s.minimum, s.maximum)
                if s.choices:
                    x = float(rng.choice(sorted(s.choices)))
                elif i % 2:  # exact steps and values between steps (rounding must agree too)
                    x = min(s.maximum, max(s.minimum, round(x / s.scale) * s.scale))
                vals[s.name] = x
            vals = fast.clip(spec.name, vals)
            assert fast.encode(spec.name, vals) == proto_b.encode(spec.name, vals), (spec.name, vals)


def test_ground_truth_events_match_the_timeline():
    sim = SimCore("train_1", seed=6, protocol=_proto())
    sim.run_for(5.0)
    hs = [e for e in sim.events if e[2] == "heel_strike"]
    assert len(hs) >= 8
    for t, leg, _ in hs:
        assert 0.0 <= t <= 5.0
    tr = sim.truth
    assert tr.last_heel_strike[0] == max(t for t, leg, k in hs if leg == "left")
    assert np.all(tr.last_toe_off <= tr.t) and np.all(tr.last_heel_strike <= tr.t)


def test_muted_frames_stop_and_resume():
    sim = SimCore("train_1", seed=7, protocol=_proto())
    sim.run_for(0.1)
    before = dict(sim.frame_counts)
    sim.muted = {"SHOE_L"}
    sim.run_for(0.1)
    assert sim.frame_counts["SHOE_L"] == before["SHOE_L"]
    assert sim.frame_counts["SHOE_R"] == before["SHOE_R"] + 20
    sim.muted = set()
    sim.run_for(0.1)
    assert sim.frame_counts["SHOE_L"] == before["SHOE_L"] + 20


def test_shank_imu_on_the_bus():
    proto = _proto()
    sim = SimCore("train_1", seed=7, protocol=_proto(), noise_scale=0.0, imu_location="left_shank")
    for _ in range(50):
        for m in sim.step():
            d = proto.decode_message(m)
            if d.name == "IMU_GYRO":
                v = sim.truth.wearer.velocity
                assert d.values["gyro_y"] == pytest.approx(-(v[0] - v[1]), abs=0.0005 + 1e-9)
    with pytest.raises(ValueError, match="imu_location"):
        SimCore("train_1", protocol=proto, imu_location="head")


def test_assist_mode_moves_the_joint_toward_the_reference():
    proto = _proto()
    sim = SimCore("train_1", seed=7, protocol=_proto(), noise_scale=0.0, mode="assist")
    sim.run_for(0.15)
    fid, data = proto.encode_command("left_hip", 0.9, 0.0)
    sim.receive_frame(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
    sim.run_for(0.002)  # the truth is refreshed on ticks with frames due (every 2 ms at least)
    tr = sim.truth
    a = sim.exo.params.assist_fraction
    assert tr.exo_mode == MODES["ASSIST"]
    assert tr.joints.position[0] == pytest.approx(tr.wearer.position[0] + a * (0.9 - tr.wearer.position[0]))
    assert tr.joints.position[1] == tr.wearer.position[1]  # no reference on the knee


def test_simulator_core_runs_without_ros():
    """Everything but sim_node must import without rclpy (the demo and the tests drive it bare)."""
    import os
    import subprocess
    import sys

    code = ("import sys, hexo_sim_node.sim_core, hexo_sim_node.bench; "
            "sys.exit(1 if 'rclpy' in sys.modules else 0)")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    assert subprocess.run([sys.executable, "-c", code], env=env, timeout=60).returncode == 0


# ------------------------------------------------------------------ command sequence counter
def _cmd(proto, name, pos, counter):
    cmd = proto.joint(name).command
    data = proto.encode(cmd.frame, {cmd.signal("position"): pos, cmd.signal("velocity"): 0.0,
                                    cmd.signal("mode"): 0, proto.mapping.counter_signal: counter})
    return can.Message(arbitration_id=proto.frame_id(cmd.frame), data=data, is_extended_id=False)


def test_frozen_command_counter_is_rejected_then_the_timeout_latches_safe_stop():
    proto = _proto()
    sim = SimCore("train_1", seed=7, protocol=_proto(), noise_scale=0.0)
    sim.run_for(0.15)
    sim.receive_frame(_cmd(proto, "left_hip", 0.5, 10))
    sim.run_for(0.005)
    assert sim.truth.joints.reference[0] == pytest.approx(0.5)
    for k in range(20):  # the sender's counter is frozen at 10: fresh values, never applied
        sim.receive_frame(_cmd(proto, "left_hip", 0.6 + 0.01 * k, 10))
        sim.run_for(0.005)
        assert np.isnan(sim.truth.joints.reference[0]) or sim.truth.joints.reference[0] == pytest.approx(0.5)
    assert sim.rx_counts["rejected_counter"] == 20 and sim.rx_counts["command"] == 1
    assert (FAULTS["COMMAND_COUNTER"], 0) in sim.exo.active_faults(sim.t)
    # only rejected frames: the command timeout stopped the drives, latched
    assert sim.exo.state == MODES["SAFE_STOP"] and sim.exo.command_timeouts == 1
    sim.receive_frame(_cmd(proto, "left_hip", 0.7, 11))
    sim.run_for(0.005)
    assert sim.exo.state == MODES["SAFE_STOP"] and sim.truth.joints.torque[0] == 0.0
    sim.operator_reset()
    sim.receive_frame(_cmd(proto, "left_hip", 0.7, 12))
    sim.run_for(0.005)
    assert sim.exo.state == MODES["ZERO_FORCE"] and sim.truth.joints.reference[0] == pytest.approx(0.7)


def test_jumping_command_counter_is_rejected_small_losses_are_not():
    proto = _proto()
    sim = SimCore("train_1", seed=7, protocol=_proto(), noise_scale=0.0)
    sim.run_for(0.15)
    accepted = []
    # 0 -> 1 ok, -> 4 ok (2 lost), -> 5 ok, -> 50 jump: rejected, -> 51 ok (judged against 50),
    # -> 51 frozen: rejected, -> 255 -> 0 wraps ok; a second sender interleaving 100, 101 ...
    for counter, ok in ((0, True), (1, True), (4, True), (5, True), (50, False), (51, True), (51, False),
                        (255, False), (0, True), (100, False), (1, False), (101, False), (2, False)):
        before = sim.rx_counts["command"]
        sim.receive_frame(_cmd(proto, "right_knee", 0.3, counter))
        accepted.append(sim.rx_counts["command"] > before)
        assert accepted[-1] == ok, (counter, accepted)
    assert sim.rx_counts["rejected_counter"] == sum(not ok for ok in accepted)
