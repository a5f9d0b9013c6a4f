"""ros2msg schema text exactly as rosbag2 writes it into an MCAP Schema record.

rosbag2 (``rosbag2_cpp::LocalMessageDefinitionSource``, Jazzy) builds the schema of a topic type
from the installed ``share/<pkg>/msg/<Type>.msg`` files: the root file's text verbatim, then for
every dependency not yet emitted, depth first, in sorted order per file::

    \\n
    ================================================================================\\n
    MSG: pkg/Type\\n
    <that file's text verbatim>

Dependencies are found with the same regular expression rosbag2 uses (first word of a line that
is not a primitive type; an unqualified name belongs to the file's own package). When a type has
no ``.msg`` file (IDL-only types) rosbag2 falls back to the ``.idl`` files with ``IDL:`` headers
and encoding ``ros2idl``; we do the same. Readers such as ``mcap_ros2`` and ``rosbags`` parse
exactly this layout, so matching it byte for byte is what makes our bags first-class.

Files are located through ``ament_index_python`` (every prefix on AMENT_PREFIX_PATH), like
``ament_index_cpp::get_package_share_directory`` does for rosbag2.
"""
from __future__ import annotations

import functools
import json
import pathlib
import re
from dataclasses import dataclass

SEPARATOR = "=" * 80

# Same pattern as rosbag2's MSG_FIELD_TYPE_REGEX / IDL_FIELD_TYPE_REGEX (ECMAScript, no multiline).
_MSG_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_IDL_INCLUDE = re.compile(r"(?:^|\n)#include\s+(?:\"|<)([a-zA-Z0-9_/]+)\.idl(?:\"|>)")
_PRIMITIVES = frozenset({
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
    "int32", "uint32", "int64", "uint64", "string",
})
_NAME = r"[a-zA-Z][a-zA-Z0-9_]*"
_NO_NAMESPACE = re.compile(rf"^({_NAME})/({_NAME})$")
_WITH_NAMESPACE = re.compile(rf"^({_NAME})/({_NAME})/({_NAME})$")


class DefinitionNotFoundError(LookupError):
    """No installed .msg/.idl file for a type (package not on AMENT_PREFIX_PATH, or wrong name)."""


@dataclass(frozen=True)
class MessageDefinition:
    """What goes into an MCAP Schema record: name, encoding and data."""

    type_name: str      # "pkg/msg/Type", the schema name rosbag2 writes
    encoding: str       # "ros2msg", "ros2idl" or "unknown"
    text: str           # full definition text with its dependency closure


def split_type_name(type_name: str) -> tuple[str, str, str]:
    """("pkg", "msg", "Type") from "pkg/msg/Type" or "pkg/Type"; ValueError names a bad input."""
    match = _NO_NAMESPACE.match(type_name)
    if match:
        return match.group(1), "msg", match.group(2)
    match = _WITH_NAMESPACE.match(type_name)
    if match:
        return match.group(1), match.group(2), match.group(3)
    raise ValueError(f"invalid ROS type name {type_name!r} (expected 'pkg/msg/Type' or 'pkg/Type')")


def normalize_type_name(type_name: str) -> str:
    """The canonical 'pkg/msg/Type' form used for topics and schema names."""
    pkg, ns, name = split_type_name(type_name)
    return f"{pkg}/{ns}/{name}"


def _share_dir(package: str) -> pathlib.Path:
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

    try:
        return pathlib.Path(get_package_share_directory(package))
    except PackageNotFoundError as exc:  # pragma: no cover - message path
        raise DefinitionNotFoundError(
            f"package {package!r} not found on AMENT_PREFIX_PATH (is the workspace sourced?)") from exc


def interface_file(type_name: str, extension: str = ".msg") -> pathlib.Path:
    """Path of the installed interface file of a type, e.g. share/std_msgs/msg/Header.msg."""
    pkg, ns, name = split_type_name(type_name)
    path = _share_dir(pkg) / ns / f"{name}{extension}"
    if not path.is_file():
        raise DefinitionNotFoundError(f"no {extension} definition for {type_name} (looked for {path})")
    return path


@functools.lru_cache(maxsize=None)
def _read(type_name: str, extension: str) -> str:
    # Byte-exact like std::ifstream: no newline translation.
    return interface_file(type_name, extension).read_bytes().decode("utf-8")


def msg_dependencies(text: str, package: str) -> list[str]:
    """Sorted 'pkg/Type' names a .msg text refers to (rosbag2's parse_msg_dependencies)."""
    deps = set()
    for match in _MSG_FIELD_TYPE.finditer(text):
        word = match.group(1)
        if word in _PRIMITIVES:
            continue
        deps.add(word if "/" in word else f"{package}/{word}")
    return sorted(deps)


def idl_dependencies(text: str) -> list[str]:
    """Sorted 'pkg/msg/Type' names an .idl text includes."""
    return sorted({m.group(1) for m in _IDL_INCLUDE.finditer(text)})


def _full_text(root: str, extension: str, max_depth: int = 50) -> str:
    seen: set[str] = set()
    header = "MSG: " if extension == ".msg" else "IDL: "

    def append(type_name: str, depth: int) -> str:
        if depth <= 0:
            raise RecursionError(f"reached max recursion depth resolving definition of {root}")
        text = _read(type_name, extension)
        if extension == ".msg":
            deps = msg_dependencies(text, split_type_name(type_name)[0])
        else:
            deps = idl_dependencies(text)
        out = text
        for dep in deps:
            if dep not in seen:
                seen.add(dep)
                out += "\n" + SEPARATOR + "\n" + header + dep + "\n" + append(dep, depth - 1)
        return out

    if extension == ".msg":
        return append(root, max_depth)
    return SEPARATOR + "\n" + header + root + "\n" + append(root, max_depth)


@functools.lru_cache(maxsize=None)
def message_definition(type_name: str) -> MessageDefinition:
    """The schema rosbag2 would write for a type: ros2msg closure, else ros2idl, else unknown."""
    canonical = normalize_type_name(type_name)
    try:
        return MessageDefinition(canonical, "ros2msg", _full_text(canonical, ".msg"))
    except DefinitionNotFoundError:
        pass
    try:
        return MessageDefinition(canonical, "ros2idl", _full_text(canonical, ".idl"))
    except DefinitionNotFoundError:
        return MessageDefinition(canonical, "unknown", "")


@functools.lru_cache(maxsize=None)
def type_description_hash(type_name: str) -> str:
    """RIHS01 type hash from the installed share/<pkg>/msg/<Type>.json, or "" when unavailable.

    rosidl (Jazzy) writes this JSON next to every .msg; its first ``type_hashes`` entry is the
    hash the RMW advertises as ``topic_type_hash`` and rosbag2 stores in channel metadata.
    """
    try:
        path = interface_file(type_name, ".json")
        data = json.loads(path.read_text(encoding="utf-8"))
        canonical = normalize_type_name(type_name)
        for entry in data.get("type_hashes", []):
            if entry.get("type_name") == canonical:
                return str(entry.get("hash_string", ""))
    except (DefinitionNotFoundError, ValueError, OSError):
        pass
    return ""
