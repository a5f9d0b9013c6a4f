"""Exact CDR length of an rclpy message, to store what DDS would have carried.

``rclpy.serialization.serialize_message`` (rmw_fastrtps, Jazzy) returns a buffer whose length is
Fast CDR's *estimated* size: up to several bytes of uninitialized memory trail the real payload
(e.g. an empty 4-joint JointState effort sequence adds 4). Over DDS only the real payload travels,
so ``ros2 bag record`` stores exact lengths, and strict readers (rosbags allows at most 3 bytes
of final padding) reject the padded form. The writer therefore trims serialized messages to the
length computed here from the message's rosidl slot types (classic little-endian CDR, XCDR1 as
used by ROS 2: primitives aligned to their size up to 8, strings/sequences prefixed by a
4-aligned uint32, offsets counted after the 4-byte encapsulation header).
"""
from __future__ import annotations

_PRIMITIVE_SIZE = {
    "boolean": 1, "octet": 1, "char": 1, "uint8": 1, "int8": 1,
    "uint16": 2, "int16": 2, "wchar": 2,
    "uint32": 4, "int32": 4, "float": 4,
    "uint64": 8, "int64": 8, "double": 8, "long double": 16,
}


class UnsupportedTypeError(TypeError):
    """A slot type this size walker does not model (the caller keeps the untrimmed bytes)."""


def _align(pos: int, size: int) -> int:
    a = min(size, 8)
    return (pos + a - 1) // a * a


def _value_size(pos: int, slot_type, value) -> int:
    cls = type(slot_type).__name__
    if cls == "BasicType":
        size = _PRIMITIVE_SIZE[slot_type.typename]
        return _align(pos, size) + size
    if cls in ("UnboundedString", "BoundedString"):
        pos = _align(pos, 4) + 4
        return pos + len(value.encode("utf-8")) + 1
    if cls == "NamespacedType":
        return message_end(pos, value)
    if cls == "Array":
        return _elements(pos, slot_type.value_type, value)
    if cls in ("UnboundedSequence", "BoundedSequence"):
        pos = _align(pos, 4) + 4
        return _elements(pos, slot_type.value_type, value)
    raise UnsupportedTypeError(f"CDR size of {cls} is not modelled")


def _elements(pos: int, value_type, values) -> int:
    if type(value_type).__name__ == "BasicType":
        size = _PRIMITIVE_SIZE[value_type.typename]
        n = len(values)
        return _align(pos, size) + n * size if n else pos
    for v in values:
        pos = _value_size(pos, value_type, v)
    return pos


def message_end(pos: int, msg) -> int:
    """Offset (relative to the CDR body) just after ``msg`` serialized at ``pos``."""
    slots = msg.__slots__
    types = msg.SLOT_TYPES
    for name, slot_type in zip(slots, types):
        if name == "_check_fields":
            continue
        pos = _value_size(pos, slot_type, getattr(msg, name))
    return pos


def exact_serialized_length(msg) -> int:
    """Bytes of the CDR payload including the 4-byte encapsulation header."""
    fields = msg.get_fields_and_field_types()
    if not fields:  # an empty struct is serialized as one dummy uint8
        return 4 + 1
    return 4 + message_end(0, msg)


def trim_serialized(msg, data: bytes) -> bytes:
    """``data`` cut to the exact CDR length of ``msg`` (unchanged if it cannot be computed)."""
    try:
        n = exact_serialized_length(msg)
    except (UnsupportedTypeError, KeyError, AttributeError):
        return data
    return data[:n] if 4 < n <= len(data) else data


def serialize(msg) -> bytes:
    """CDR bytes of an rclpy message exactly as DDS carries them (rclpy's, trimmed)."""
    from rclpy.serialization import serialize_message

    return trim_serialized(msg, serialize_message(msg))


# -- the same walk over serialized bytes (no message objects), for data handed to write() -------

def _bytes_value_end(buf, pos: int, slot_type) -> int:
    cls = type(slot_type).__name__
    if cls == "BasicType":
        size = _PRIMITIVE_SIZE[slot_type.typename]
        return _align(pos, size) + size
    if cls in ("UnboundedString", "BoundedString"):
        pos = _align(pos, 4)
        (n,) = _U32.unpack_from(buf, pos)
        return pos + 4 + n
    if cls == "NamespacedType":
        return _bytes_struct_end(buf, pos, _message_class(slot_type))
    if cls == "Array":
        return _bytes_elements(buf, pos, slot_type.value_type, slot_type.size)
    if cls in ("UnboundedSequence", "BoundedSequence"):
        pos = _align(pos, 4)
        (n,) = _U32.unpack_from(buf, pos)
        return _bytes_elements(buf, pos + 4, slot_type.value_type, n)
    raise UnsupportedTypeError(f"CDR size of {cls} is not modelled")


def _bytes_elements(buf, pos: int, value_type, n: int) -> int:
    if type(value_type).__name__ == "BasicType":
        size = _PRIMITIVE_SIZE[value_type.typename]
        return _align(pos, size) + n * size if n else pos
    for _ in range(n):
        pos = _bytes_value_end(buf, pos, value_type)
    return pos


def _bytes_struct_end(buf, pos: int, msg_class) -> int:
    for name, slot_type in zip(msg_class.__slots__, msg_class.SLOT_TYPES):
        if name != "_check_fields":
            pos = _bytes_value_end(buf, pos, slot_type)
    return pos


def _message_class(namespaced_type):
    import importlib

    module = importlib.import_module(".".join(namespaced_type.namespaces))
    return getattr(module, namespaced_type.name)


_U32 = __import__("struct").Struct("<I")


def trim_payload(data: bytes, msg_class) -> bytes:
    """Serialized bytes of ``msg_class`` without the uninitialised tail rclpy may leave.

    Only little-endian payloads are walked; more than 3 bytes after the last field (more than
    any final alignment a DDS payload carries) are cut. Anything unexpected -> ``data`` as is.
    """
    if len(data) < 4 or data[1] != 1:
        return data
    try:
        body = memoryview(data)[4:]
        end = 4 + _bytes_struct_end(body, 0, msg_class)
    except (UnsupportedTypeError, KeyError, AttributeError, ImportError, __import__("struct").error):
        return data
    return bytes(data[:end]) if 4 < end and len(data) - end > 3 else data
