"""The simulator against the real bridge core (hexo_can_bridge.core.BridgeCore), in process, on
simulated time: every frame the sim sends is understood, joint states carry the truth, the
bridge's references reach the sim's drives (after the operator resets the bridge, then the ARM),
and the bridge's watchdog stops the sim, which stays stopped."""
import pathlib

import can
import numpy as np

from hexo_can_bridge.core import BridgeCore
from hexo_can_bridge.protocol import Protocol
from hexo_sim_node.exoskeleton import MODES
from hexo_sim_node.sim_core import SimCore
from hexo_sim_node.wearer import JOINTS

CONFIG = pathlib.Path(__file__).resolve().parents[2] / "config"


class _Sink:
    def __init__(self):
        self.joint_states, self.imus, self.wrenches, self.shoe, self.statuses = [], [], [], [], []

    def joint_state(self, s):
        self.joint_states.append(s)

    def imu(self, s):
        self.imus.append(s)

    def wrench(self, s):
        self.wrenches.append(s)

    def shoes(self, s):
        self.shoe.append(s)

    def status(self, s):
        self.statuses.append(s)


def _loop(subject="train_1", seconds=1.0, reference=None, stop_refs_at=None, reset_at=0.05):
    load = lambda: Protocol.load(CONFIG / "hexo.dbc", CONFIG / "can_mapping.yaml")
    sim = SimCore(subject, seed=1, protocol=load(), noise_scale=0.0)
    sink = _Sink()
    truths = {}

    def send(fid, data):
        sim.receive_frame(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
        return True

    core = BridgeCore(load(), sink, send, clock=lambda: sim.t)
    reset = None
    for _ in range(int(round(seconds / sim.dt))):
        for m in sim.step():
            core.handle(m, now=sim.t)
        truths[round(sim.t, 6)] = sim.truth
        if reference is not None and sim.tick % 5 == 0 and (stop_refs_at is None or sim.t < stop_refs_at):
            pos, vel = reference(sim)
            assert core.on_reference(list(JOINTS), pos, vel, 0, now=sim.t, stamp=sim.t)
        if reference is not None and sim.tick % 5 == 0:  # the command period (DBC: 5 ms)
            if reset is None and sim.t >= reset_at:
                reset = core.operator_reset(now=sim.t)  # the bridge first (it stops sending safe stop) ...
                assert reset[0], reset
            core.tick(now=sim.t)
            if reset is not None and reset[0] is True:
                sim.operator_reset()  # ... then the ARM panel
                reset = (None, reset[1])
    return sim, core, sink, truths


def test_bridge_understands_every_frame_and_joint_states_carry_the_truth():
    sim, core, sink, truths = _loop(seconds=1.0)
    assert sum(core.health.errors.values()) == 0 and not core.health.unknown_ids
    assert core.published["joint_state"] == 500 and core.published["imu"] == 200
    assert len(sink.wrenches) == 300 and len(sink.shoe) == 400
    q = 1e-4  # position scale of the encoder frames (the DBC's), asserted independently below
    assert core.p.signal_scale("JOINT_ENC_LH", "position") == q
    for js in sink.joint_states:
        tr = truths[round(js.stamp, 6)]
        # DBC step plus half an encoder count (2 pi / (4096 counts x gear ratio))
        np.testing.assert_allclose(js.position, tr.wearer.position, atol=q / 2 + sim.exo.params.encoder_resolution.max() / 2 + 1e-9)
        np.testing.assert_allclose(js.velocity, tr.wearer.velocity, atol=0.0005 + 1e-9)
        np.testing.assert_allclose(js.effort, 0.0, atol=0.005)  # no reference yet: no torque
    assert sink.statuses[-1].mode == MODES["ZERO_FORCE"]


def test_bridge_references_reach_the_drives_and_its_watchdog_stops_the_sim():
    offset = np.array([0.05, -0.04, 0.03, 0.06])

    def reference(sim):
        st = sim.wearer.state(sim.t)
        return list(st.position + offset), list(st.velocity)

    sim, core, sink, truths = _loop(seconds=1.0, reference=reference, stop_refs_at=0.6)
    k, d = sim.exo.params.stiffness, sim.exo.params.damping
    # 0.05 s (reset) .. 0.7 s (0.6 s + the 0.1 s reference timeout) at 200 Hz, 4 joints
    assert 4 * 128 <= sim.rx_counts["command"] <= 4 * 131 and sim.rx_counts["rejected"] == 0
    assert core.watchdog.envelope_limited_ticks < core.watchdog.command_ticks  # converged, then follows
    mid = [js for js in sink.joint_states if 0.3 < js.stamp < 0.55]
    assert len(mid) > 100
    for js in mid:
        tr = truths[round(js.stamp, 6)]
        ref, refv = tr.joints.reference, tr.joints.reference_velocity
        # the drive tracks the bridge's latest command: the reference extrapolated to the tick
        # (<= 5 ms old at 200 Hz while the wearer moves), through the envelope, quantized
        assert np.all(np.abs(ref - (tr.wearer.position + offset)) <= np.abs(tr.wearer.velocity) * 0.0051 + 0.01)
        expected = k * (ref - tr.wearer.position) + d * (refv - tr.wearer.velocity)
        np.testing.assert_allclose(js.effort, expected, atol=0.005 + 1e-9)  # torque frame step 0.01 Nm
    # references stop at 0.6 s: the bridge's watchdog sends safe stop, the ARM latches it
    assert sim.exo.state == MODES["SAFE_STOP"] and core.watchdog.safe_stop_reason == "REFERENCE_TIMEOUT"
    assert sink.statuses[-1].mode == MODES["SAFE_STOP"]
    assert all(abs(e) < 0.005 for e in sink.joint_states[-1].effort)
