"""Signing ROS messages (hexo_common/ros_signing.py).

The expected mac is recomputed here from an independently built message (fresh instance, empty
Signature) serialized with rclpy and HMAC'd with hashlib. Round trips on JointReference,
ProMPWeights and OperatorReset.Request; flipping any single field after signing gives "forged";
MessageVerifier.check never raises (malformed signature fields, non-messages); the node helpers
read the read-only `key_file` parameter and fail with a message naming it and hexo-keygen.
"""
from __future__ import annotations

import copy
import hashlib
import hmac
import os
import random
import struct
import time

import pytest
from hypothesis import given, settings, strategies as st

pytest.importorskip("rclpy")
hexo_msg = pytest.importorskip("hexo_msgs.msg")

from rclpy.serialization import serialize_message  # noqa: E402

from hexo_msgs.msg import JointReference, ProMPWeights, Signature  # noqa: E402
from hexo_msgs.srv import OperatorReset  # noqa: E402

from hexo_common.ros_signing import (  # noqa: E402
    MessageVerifier, message_type_name, sign_message, signature_payload, signer_from_node, verifier_from_node,
)
from hexo_common.signing import (  # noqa: E402
    LINK_ADAPTER, LINK_GENERATOR, LINK_OPERATOR, Signer, SigningKeyError, Verifier, create_key_file,
)

KEY = bytes(range(7, 39))
NAMES = ["left_hip", "left_knee", "right_hip", "right_knee"]


def make_reference(**over):
    m = JointReference()
    m.header.stamp.sec, m.header.stamp.nanosec = 1_700_000_000, 123_456_789
    m.header.frame_id = ""
    m.joint_names = list(NAMES)
    m.position = [0.1, 0.4, -0.2, 0.05]
    m.velocity = [0.5, -1.0, 0.25, 0.0]
    m.position_sigma = [0.01, 0.02, 0.01, 0.02]
    m.status = JointReference.LIMITED
    for k, v in over.items():
        setattr(m, k, v)
    return m


def make_weights():
    w = ProMPWeights()
    w.header.stamp.sec = 12
    w.leg = "left"
    w.joint_names = ["left_hip", "left_knee"]
    w.num_basis = 3
    w.basis_width = 2.5
    w.mean = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]
    w.covariance = [float(i) / 100 for i in range(36)]
    w.update_count = 7
    w.version = 2**40 + 3
    return w


def make_reset():
    return OperatorReset.Request(reason="operator alice: wearer ready")


def _s(text):
    b = text.encode("utf-8")
    return struct.pack("<I", len(b)) + b


def _d(values):
    return struct.pack("<I", len(values)) + b"".join(struct.pack("<d", v) for v in values)


# The canonical encodings of the three messages above, written out by hand from the documented
# layout (fields in order, little endian, uint32 counts; the top-level signature left out).
EXPECTED_PAYLOAD = {
    "hexo_msgs/msg/JointReference": (
        struct.pack("<iI", 1_700_000_000, 123_456_789) + _s("")                       # header
        + struct.pack("<I", 4) + b"".join(_s(n) for n in NAMES)                        # joint_names
        + _d([0.1, 0.4, -0.2, 0.05]) + _d([0.5, -1.0, 0.25, 0.0]) + _d([0.01, 0.02, 0.01, 0.02])
        + bytes([2])),                                                                 # status LIMITED
    "hexo_msgs/msg/ProMPWeights": (
        struct.pack("<iI", 12, 0) + _s("") + _s("left")
        + struct.pack("<I", 2) + _s("left_hip") + _s("left_knee")
        + struct.pack("<I", 3) + struct.pack("<d", 2.5)
        + _d([0.1, 0.2, 0.3, 0.4, 0.5, 0.6]) + _d([float(i) / 100 for i in range(36)])
        + struct.pack("<IQ", 7, 2**40 + 3)),
    "hexo_msgs/srv/OperatorReset_Request": _s("operator alice: wearer ready"),
}


def independent_mac(type_name, link, ts):
    data = (b"HEXO-SIG-1" + type_name.encode() + b"\0" + bytes([link]) + ts.to_bytes(8, "little")
            + EXPECTED_PAYLOAD[type_name])
    return hmac.new(KEY, data, hashlib.sha256).digest()[:16]


class Clock:
    def __init__(self):
        self.t = 1_800_000_000.0

    def __call__(self):
        return self.t


@pytest.mark.parametrize("factory,type_name", [
    (make_reference, "hexo_msgs/msg/JointReference"),
    (make_weights, "hexo_msgs/msg/ProMPWeights"),
    (make_reset, "hexo_msgs/srv/OperatorReset_Request"),
])
def test_round_trip_and_independent_mac(factory, type_name):
    clock = Clock()
    msg = factory()
    assert message_type_name(msg) == type_name
    assert signature_payload(msg) == EXPECTED_PAYLOAD[type_name]
    sign_message(Signer(KEY, LINK_GENERATOR, clock=clock), msg)
    assert msg.signature.link_id == LINK_GENERATOR
    assert msg.signature.timestamp == 1_800_000_000_000_000
    assert bytes(msg.signature.mac) == independent_mac(type_name, LINK_GENERATOR, msg.signature.timestamp)
    assert signature_payload(msg) == EXPECTED_PAYLOAD[type_name]   # the signature itself is not signed
    # Over the wire (CDR round trip) it still verifies, once.
    from rclpy.serialization import deserialize_message

    received = deserialize_message(serialize_message(msg), type(msg))
    v = MessageVerifier(Verifier(KEY, clock=clock))
    assert v.check(received) is None
    assert bytes(received.signature.mac) == bytes(msg.signature.mac)   # check() leaves the message as it was
    assert v.check(received) == "replayed"
    assert v.accepted == 1 and dict(v.rejected) == {"replayed": 1}


def test_cdr_is_not_deterministic_but_the_signed_payload_is():
    """Why the payload is not serialize_message(): Fast CDR leaves padding bytes uninitialised."""
    from rclpy.serialization import deserialize_message

    rng = random.Random(3)
    clock = Clock()
    cdr, payloads = set(), set()
    for factory in (make_reference, make_weights, make_reset):
        msg = sign_message(Signer(KEY, LINK_GENERATOR, clock=clock), factory())
        for i in range(100):
            # Junk of varied sizes through the serializer, so reused buffers hold leftovers.
            serialize_message(make_reference(joint_names=["x" * rng.randint(1, 90)], position=[rng.random()] * i))
            wire = serialize_message(msg)
            cdr.add((type(msg).__name__, wire))
            received = deserialize_message(wire, type(msg))
            payloads.add((type(msg).__name__, signature_payload(received)))
            assert MessageVerifier(Verifier(KEY, clock=clock)).check(received) is None
    # Informative only (garbage in padding is not guaranteed to differ): typically > 3.
    print(f"\n3 signed messages serialized 100 times each: {len(cdr)} distinct CDR byte strings, "
          f"{len(payloads)} distinct signed payloads")
    assert len(payloads) == 3


def _flips(msg):
    """(field, mutate) pairs: each changes exactly one field of a JointReference/ProMPWeights/request."""
    t = message_type_name(msg)
    if t.endswith("JointReference"):
        return [
            ("header.stamp.nanosec", lambda m: setattr(m.header.stamp, "nanosec", m.header.stamp.nanosec + 1)),
            ("header.frame_id", lambda m: setattr(m.header, "frame_id", "x")),
            ("joint_names", lambda m: setattr(m, "joint_names", ["left_knee", "left_hip", "right_hip", "right_knee"])),
            ("position[1]", lambda m: m.position.__setitem__(1, m.position[1] + 1e-12)),
            ("velocity[3]", lambda m: m.velocity.__setitem__(3, -0.0)),
            ("position_sigma", lambda m: setattr(m, "position_sigma", [])),
            ("status", lambda m: setattr(m, "status", JointReference.OK)),
        ]
    if t.endswith("ProMPWeights"):
        return [
            ("leg", lambda m: setattr(m, "leg", "right")),
            ("num_basis", lambda m: setattr(m, "num_basis", 4)),
            ("basis_width", lambda m: setattr(m, "basis_width", 2.5000001)),
            ("mean[5]", lambda m: m.mean.__setitem__(5, 0.61)),
            ("covariance[0]", lambda m: m.covariance.__setitem__(0, 1e-300)),
            ("update_count", lambda m: setattr(m, "update_count", 8)),
            ("version", lambda m: setattr(m, "version", m.version + 1)),
        ]
    return [("reason", lambda m: setattr(m, "reason", "operator mallory: wearer ready"))]


@pytest.mark.parametrize("factory", [make_reference, make_weights, make_reset])
def test_a_single_changed_field_is_forged(factory):
    clock = Clock()
    signed = sign_message(Signer(KEY, LINK_ADAPTER, clock=clock), factory())
    for field, mutate in _flips(signed):
        m = copy.deepcopy(signed)
        mutate(m)
        v = MessageVerifier(Verifier(KEY, clock=clock))
        assert v.check(m) == "forged", field
        assert v.check(copy.deepcopy(signed)) is None, field   # the original still verifies after the forgery


def test_signature_fields_are_covered():
    clock = Clock()
    v = MessageVerifier(Verifier(KEY, clock=clock))
    signed = sign_message(Signer(KEY, LINK_GENERATOR, clock=clock), make_reference())
    for mutate in (lambda s: setattr(s, "link_id", LINK_OPERATOR), lambda s: setattr(s, "timestamp", s.timestamp + 1),
                   lambda s: s.mac.__setitem__(0, s.mac[0] ^ 1), lambda s: setattr(s, "mac", list(s.mac)[:8])):
        m = copy.deepcopy(signed)
        mutate(m.signature)
        assert v.check(m) == "forged"
    assert v.check(make_reference()) == "unsigned"
    other = sign_message(Signer(bytes(32), LINK_GENERATOR, clock=clock), make_reference())  # wrong key
    assert v.check(other) == "forged"
    assert v.accepted == 0


def test_check_never_raises_on_non_messages():
    v = MessageVerifier(Verifier(KEY))

    class Weird:
        signature = None

    class Weird2:
        class signature:  # noqa: N801
            mac = b"\x01" * 16
            link_id = 1
            timestamp = 5

    for obj in (None, 5, "x", object(), Weird(), Weird2(), Signature()):
        assert v.check(obj) in ("unsigned", "forged")
    assert v.accepted == 0


@settings(max_examples=150, deadline=None, derandomize=True)
@given(link=st.integers(0, 255), ts=st.integers(0, 2**64 - 1), mac=st.lists(st.integers(0, 255), max_size=24),
       pos=st.lists(st.floats(allow_nan=True), max_size=6))
def test_arbitrary_signature_fields_never_raise_and_never_verify(link, ts, mac, pos):
    v = MessageVerifier(Verifier(KEY))
    m = make_reference(position=pos)
    m.signature = Signature(link_id=link, timestamp=ts, mac=mac)
    assert v.check(m) == ("unsigned" if not mac else "forged")


def _node(name, key_file=None):
    import rclpy
    from rclpy.parameter import Parameter

    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    overrides = [] if key_file is None else [Parameter("key_file", value=str(key_file))]
    node = rclpy.create_node(name, context=ctx, parameter_overrides=overrides, start_parameter_services=False)
    return ctx, node


def _close(ctx, node):
    import rclpy

    node.destroy_node()
    rclpy.shutdown(context=ctx)


def test_node_helpers_read_the_key_file_parameter(tmp_path):
    path = tmp_path / "command.key"
    create_key_file(str(path))
    ctx, node = _node("sign_helper_test", path)
    try:
        signer = signer_from_node(node, LINK_GENERATOR)
        verifier = verifier_from_node(node)     # the parameter is declared once, shared
        assert node.describe_parameter("key_file").read_only
        assert "hexo-keygen" in node.describe_parameter("key_file").description
        msg = sign_message(signer, make_reference())
        assert verifier.check(msg) is None
        assert isinstance(verifier, MessageVerifier) and verifier.accepted == 1
    finally:
        _close(ctx, node)


def test_node_helpers_default_path_and_clear_errors(tmp_path, monkeypatch):
    monkeypatch.setenv("HEXO_KEY_FILE", str(tmp_path / "default.key"))
    ctx, node = _node("sign_helper_missing")
    try:
        with pytest.raises(SigningKeyError) as info:
            signer_from_node(node, LINK_GENERATOR)
        msg = str(info.value)
        assert "key_file" in msg and "hexo-keygen" in msg and str(tmp_path / "default.key") in msg
        create_key_file(str(tmp_path / "default.key"))      # "" = $HEXO_KEY_FILE
        assert verifier_from_node(node).check(sign_message(signer_from_node(node, 1), make_reference())) is None
    finally:
        _close(ctx, node)
    loose = tmp_path / "loose.key"
    create_key_file(str(loose))
    os.chmod(loose, 0o644)
    ctx, node = _node("sign_helper_loose", loose)
    try:
        with pytest.raises(SigningKeyError) as info:
            verifier_from_node(node)
        assert "key_file" in str(info.value) and "0644" in str(info.value) and "chmod 600" in str(info.value)
    finally:
        _close(ctx, node)


def test_sign_verify_cost_benchmark_print():
    """Benchmark print (not a timed assertion): sign + verify of a 4-joint JointReference."""
    clock = Clock()
    signer, v = Signer(KEY, LINK_GENERATOR, clock=clock), MessageVerifier(Verifier(KEY, clock=clock))
    msg = make_reference()
    n = 2000
    t0 = time.perf_counter()
    for _ in range(n):
        sign_message(signer, msg)
    t1 = time.perf_counter()
    results = []
    for _ in range(n):
        sign_message(signer, msg)
        results.append(v.check(msg))
    t2 = time.perf_counter()
    sign_us = (t1 - t0) / n * 1e6
    both_us = (t2 - t1) / n * 1e6
    print(f"\nJointReference (4 joints): sign {sign_us:.1f} us, sign+verify {both_us:.1f} us "
          f"(verify ~{both_us - sign_us:.1f} us), n={n}")
    assert results == [None] * n
