"""hexo_common.signing applied to ROS messages (hexo_msgs with a ``signature`` field).

The signed payload of a message is ``rclpy.serialization.serialize_message`` (CDR) of a shallow
copy of it whose ``signature`` is empty (link_id 0, timestamp 0, mac []); the type name is the ROS
name of its class ("hexo_msgs/msg/JointReference", or "hexo_msgs/srv/OperatorReset_Request" for a
service request). The signature itself is carried in ``msg.signature`` (hexo_msgs/Signature).

    signer = signer_from_node(node, LINK_GENERATOR)      # reads parameter key_file
    pub.publish(sign_message(signer, msg))

    verifier = verifier_from_node(node)                   # a MessageVerifier
    reason = verifier.check(msg)                          # None = accepted, else a reason str
"""
from __future__ import annotations

import copy
import time

from rclpy.serialization import serialize_message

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
    "signature_payload",
    "sign_message",
    "MessageVerifier",
    "declare_key_file_parameter",
    "key_from_node",
    "signer_from_node",
    "verifier_from_node",
    "KEY_FILE_PARAMETER",
]

#: Name of the node parameter holding the key file path ("" = default_key_path()).
KEY_FILE_PARAMETER = "key_file"


def message_type_name(msg) -> str:
    """ROS type name of ``msg``'s class, e.g. "hexo_msgs/msg/JointReference" (from its module path)."""
    cls = type(msg)
    parts = cls.__module__.split(".")
    if len(parts) < 3 or parts[1] not in ("msg", "srv", "action"):
        raise TypeError(f"{cls.__module__}.{cls.__name__} is not a generated ROS interface class")
    return f"{parts[0]}/{parts[1]}/{cls.__name__}"


def signature_payload(msg) -> bytes:
    """CDR bytes of ``msg`` with its ``signature`` field empty (``msg`` itself is not modified)."""
    blank = copy.copy(msg)
    blank.signature = type(msg.signature)()
    return serialize_message(blank)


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
