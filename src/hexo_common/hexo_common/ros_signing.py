"""hexo_common.signing applied to ROS messages (hexo_msgs with a ``signature`` field).

The signed payload of a message is its *canonical encoding* (below) with the top-level
``signature`` field left out; the type name is the ROS name of its class
("hexo_msgs/msg/JointReference", or "hexo_msgs/srv/OperatorReset_Request" for a service
request). The signature itself is carried in ``msg.signature`` (hexo_msgs/Signature), whose
link_id and timestamp the mac binds separately (hexo_common/signing.py).

Why not the CDR bytes of ``rclpy.serialization.serialize_message``: Fast CDR leaves alignment
padding (and the tail of the buffer) uninitialised, so the same message serializes to different
bytes from one call to the next (measured: junk bytes after a string before a float64 array), and a
receiver re-serializing what it received would not reproduce the sender's bytes. The canonical
encoding is deterministic and independent of the rmw and of the CDR version:

* fields in declaration order, nested messages recursively (all their fields);
* bool: 1 byte (0/1); byte/char/int8/uint8: 1 byte; (u)int16/32/64: little-endian, fixed width;
  float32/float64: IEEE 754 little-endian (bit exact: -0.0 != 0.0, NaN payload kept);
* string: uint32 LE byte length + UTF-8 bytes; wstring: uint32 LE byte length + UTF-16-LE;
* array / bounded or unbounded sequence: uint32 LE element count + the elements.

    signer = signer_from_node(node, LINK_GENERATOR)      # reads parameter key_file
    pub.publish(sign_message(signer, msg))

    verifier = verifier_from_node(node)                   # a MessageVerifier
    reason = verifier.check(msg)                          # None = accepted, else a reason str
"""
from __future__ import annotations

import struct
import time

from rosidl_parser import definition as _idl

from hexo_common.signing import (  # noqa: F401  (re-exported for nodes)
    LINK_ADAPTER,
    LINK_GENERATOR,
    LINK_OPERATOR,
    LINK_TOOL,
    REJECT_REASONS,
    Signer,
    SigningKeyError,
    Verifier,
    default_key_path,
    load_key,
)

__all__ = [
    "message_type_name",
    "canonical_encoding",
    "signature_payload",
    "sign_message",
    "MessageVerifier",
    "declare_key_file_parameter",
    "key_from_node",
    "signer_from_node",
    "verifier_from_node",
    "KEY_FILE_PARAMETER",
    "SIGNATURE_FIELD",
]

#: Name of the node parameter holding the key file path ("" = default_key_path()).
KEY_FILE_PARAMETER = "key_file"
#: The top-level field carrying the signature (left out of the signed payload).
SIGNATURE_FIELD = "signature"


def message_type_name(msg) -> str:
    """ROS type name of ``msg``'s class, e.g. "hexo_msgs/msg/JointReference" (from its module path)."""
    cls = type(msg)
    parts = cls.__module__.split(".")
    if len(parts) < 3 or parts[1] not in ("msg", "srv", "action") or not hasattr(cls, "SLOT_TYPES"):
        raise TypeError(f"{cls.__module__}.{cls.__name__} is not a generated ROS interface class")
    return f"{parts[0]}/{parts[1]}/{cls.__name__}"


_STRUCT = {"boolean": "?", "float": "f", "double": "d", "int8": "b", "uint8": "B", "int16": "h",
           "uint16": "H", "int32": "i", "uint32": "I", "int64": "q", "uint64": "Q"}
_BYTE_TYPES = ("octet", "char", "byte")
_U32 = struct.Struct("<I")


def _byte_value(v) -> bytes:
    if isinstance(v, (bytes, bytearray)):
        if len(v) != 1:
            raise ValueError("byte field must hold exactly one byte")
        return bytes(v)
    if isinstance(v, str):
        if len(v) != 1:
            raise ValueError("char field must hold exactly one character")
        return v.encode("latin-1")
    return struct.pack("<B", v)


def _scalar_encoder(t):
    """fn(value, out: list[bytes]) for one value of rosidl type ``t``."""
    if isinstance(t, _idl.BasicType):
        if t.typename in _STRUCT:
            st = struct.Struct("<" + _STRUCT[t.typename])
            return lambda v, out: out.append(st.pack(v))
        if t.typename in _BYTE_TYPES:
            return lambda v, out: out.append(_byte_value(v))
        raise TypeError(f"type {t.typename} has no canonical encoding")
    if isinstance(t, _idl.AbstractWString):
        def wstring(v, out):
            b = v.encode("utf-16-le")
            out.append(_U32.pack(len(b)))
            out.append(b)
        return wstring
    if isinstance(t, _idl.AbstractString):
        def string(v, out):
            b = v.encode("utf-8")
            out.append(_U32.pack(len(b)))
            out.append(b)
        return string
    if isinstance(t, _idl.NamespacedType):
        return lambda v, out: _encode_into(v, out, skip=None)
    raise TypeError(f"type {t!r} has no canonical encoding")


def _field_encoder(t):
    if isinstance(t, _idl.AbstractNestedType):  # Array, BoundedSequence, UnboundedSequence
        vt = t.value_type
        if isinstance(vt, _idl.BasicType) and vt.typename in _STRUCT:
            code = _STRUCT[vt.typename]

            def numeric_seq(v, out):
                n = len(v)
                out.append(struct.pack(f"<I{n}{code}", n, *v))
            return numeric_seq
        each = _scalar_encoder(vt)

        def seq(v, out):
            out.append(_U32.pack(len(v)))
            for x in v:
                each(x, out)
        return seq
    return _scalar_encoder(t)


_PLANS: dict = {}


def _plan(cls):
    plan = _PLANS.get(cls)
    if plan is None:
        names = list(cls._fields_and_field_types)
        plan = [(name, _field_encoder(t)) for name, t in zip(names, cls.SLOT_TYPES)]
        if len(_PLANS) < 1024:  # bounded: one entry per interface class
            _PLANS[cls] = plan
    return plan


def _encode_into(msg, out, skip):
    for name, enc in _plan(type(msg)):
        if name != skip:
            enc(getattr(msg, name), out)


def canonical_encoding(msg, skip_field: str | None = None) -> bytes:
    """The canonical encoding (module doc) of ``msg``, without its top-level field ``skip_field``."""
    out: list[bytes] = []
    _encode_into(msg, out, skip_field)
    return b"".join(out)


def signature_payload(msg) -> bytes:
    """The bytes that are signed: canonical encoding of ``msg`` without its ``signature`` field (``msg`` unchanged)."""
    if not hasattr(msg, SIGNATURE_FIELD):
        raise TypeError(f"{type(msg).__name__} has no {SIGNATURE_FIELD} field")
    return canonical_encoding(msg, SIGNATURE_FIELD)


def sign_message(signer: Signer, msg):
    """Fill ``msg.signature`` (link_id, timestamp, mac) signed by ``signer``; returns ``msg``.

    Sign after the last change to ``msg`` (any later change makes it "forged" at the receiver).
    """
    link_id, ts, mac = signer.sign(message_type_name(msg), signature_payload(msg))
    sig = type(msg.signature)()
    sig.link_id = link_id
    sig.timestamp = ts
    sig.mac = list(mac)
    msg.signature = sig
    return msg


class MessageVerifier:
    """Checks ``msg.signature`` of received messages with a :class:`~hexo_common.signing.Verifier`.

    ``check(msg)`` returns None when accepted, else a reason in REJECT_REASONS; it never raises on
    any input: a message without a ``signature`` field is "unsigned", a malformed signature or a
    message that cannot be serialized is "forged". Counters: ``rejected`` (Counter per reason),
    ``accepted`` (shared with ``verifier``).
    """

    def __init__(self, verifier: Verifier):
        self.verifier = verifier

    @property
    def rejected(self):
        return self.verifier.rejected

    @property
    def accepted(self) -> int:
        return self.verifier.accepted

    def check(self, msg):
        try:
            sig = msg.signature
        except Exception:
            return self.verifier.reject("unsigned")
        try:
            mac = bytes(sig.mac)
            if len(mac) == 0:
                return self.verifier.reject("unsigned")
            link_id = sig.link_id
            ts = sig.timestamp
            type_name = message_type_name(msg)
            payload = signature_payload(msg)
        except Exception:
            return self.verifier.reject("forged")
        return self.verifier.check(type_name, link_id, ts, mac, payload)


def declare_key_file_parameter(node) -> str:
    """Declare (once) the read-only string parameter ``key_file`` on ``node``; returns the key path to use."""
    from rcl_interfaces.msg import ParameterDescriptor, ParameterType

    if not node.has_parameter(KEY_FILE_PARAMETER):
        node.declare_parameter(
            KEY_FILE_PARAMETER, "",
            ParameterDescriptor(
                type=ParameterType.PARAMETER_STRING,
                read_only=True,
                description=("Command signing key file (made by hexo-keygen, mode 0600), shared by every node "
                             "of the deployment; '' = $HEXO_KEY_FILE or ~/.config/hexo/command.key")))
    value = node.get_parameter(KEY_FILE_PARAMETER).value
    if value is None or value == "":
        return default_key_path()
    if not isinstance(value, str):
        raise SigningKeyError(f"parameter {KEY_FILE_PARAMETER} of node {node.get_name()} must be a string path")
    return value


def key_from_node(node) -> bytes:
    """The key named by ``node``'s ``key_file`` parameter; SigningKeyError naming the parameter and hexo-keygen."""
    try:
        path = declare_key_file_parameter(node)
        return load_key(path)
    except SigningKeyError as e:
        raise SigningKeyError(
            f"node {node.get_name()}: parameter {KEY_FILE_PARAMETER}: {e} "
            f"(set `-p {KEY_FILE_PARAMETER}:=PATH` to a key made by `hexo-keygen PATH`)") from e
    except Exception as e:  # e.g. an override of the wrong type
        raise SigningKeyError(
            f"node {node.get_name()}: parameter {KEY_FILE_PARAMETER} is invalid: {e} "
            f"(a string path to a key made by `hexo-keygen PATH`)") from e


def signer_from_node(node, link_id: int, clock=time.time) -> Signer:
    """A :class:`Signer` for ``link_id`` with the key of ``node``'s ``key_file`` parameter."""
    return Signer(key_from_node(node), link_id, clock=clock)


def verifier_from_node(node, max_age: float = 1.0, future_tolerance: float = 0.5,
                       clock=time.time) -> MessageVerifier:
    """A :class:`MessageVerifier` with the key of ``node``'s ``key_file`` parameter."""
    return MessageVerifier(Verifier(key_from_node(node), max_age=max_age,
                                    future_tolerance=future_tolerance, clock=clock))
