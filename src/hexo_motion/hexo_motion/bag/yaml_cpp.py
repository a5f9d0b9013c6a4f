"""A tiny block-style YAML emitter that reproduces yaml-cpp's ``YAML::Dump`` layout.

rosbag2 serializes its bag metadata and the ``offered_qos_profiles`` channel metadata with
yaml-cpp. Any YAML parser reads PyYAML's output too, but matching yaml-cpp's layout (sequences
indented under their key, ``[]`` for an empty sequence on its own line, ``~`` for null, ``""`` for
an empty string, no trailing newline) lets a byte comparison against a real rosbag2 bag succeed.
Only the node kinds rosbag2 uses are supported: dict, list, str, int, bool, None.
"""
from __future__ import annotations

import json
import re

_PLAIN = re.compile(r"^[A-Za-z0-9_/][A-Za-z0-9_/.\-]*$")
_SPECIAL = re.compile(
    r"^(?:~|null|Null|NULL|true|True|TRUE|false|False|FALSE|yes|Yes|YES|no|No|NO|on|On|ON|off|Off|OFF"
    r"|y|Y|n|N|[-+]?(?:\d[\d_]*)?\.?\d*(?:[eE][-+]?\d+)?|0x[0-9a-fA-F]+|0o[0-7]+|\.inf|\.nan)$")


def scalar(value) -> str:
    """One scalar as yaml-cpp writes it (strings are quoted only when plain would be misread)."""
    if value is None:
        return "~"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)
    text = str(value)
    if text and _PLAIN.match(text) and not _SPECIAL.match(text):
        return text
    return json.dumps(text, ensure_ascii=False)


def _value_lines(key_prefix: str, value, indent: int) -> list[str]:
    pad = " " * indent
    if isinstance(value, dict):
        if not value:
            return [f"{pad}{key_prefix}", f"{pad}  {{}}"]
        return [f"{pad}{key_prefix}"] + _map_lines(value, indent + 2)
    if isinstance(value, (list, tuple)):
        if not value:
            return [f"{pad}{key_prefix}", f"{pad}  []"]
        return [f"{pad}{key_prefix}"] + _seq_lines(value, indent + 2)
    return [f"{pad}{key_prefix} {scalar(value)}"]


def _map_lines(mapping: dict, indent: int) -> list[str]:
    lines: list[str] = []
    for key, value in mapping.items():
        lines += _value_lines(f"{scalar(key)}:", value, indent)
    return lines


def _seq_lines(items, indent: int) -> list[str]:
    pad = " " * indent
    lines: list[str] = []
    for item in items:
        if isinstance(item, dict) and item:
            sub = _map_lines(item, indent + 2)
            sub[0] = pad + "- " + sub[0].lstrip(" ")
            lines += sub
        elif isinstance(item, (list, tuple)) and item:
            sub = _seq_lines(item, indent + 2)
            sub[0] = pad + "- " + sub[0].lstrip(" ")
            lines += sub
        elif isinstance(item, dict):
            lines.append(pad + "- {}")
        elif isinstance(item, (list, tuple)):
            lines.append(pad + "- []")
        else:
            lines.append(pad + "- " + scalar(item))
    return lines


def dump(node) -> str:
    """``YAML::Dump(node)`` for a dict or list root (no trailing newline, like yaml-cpp)."""
    if isinstance(node, dict):
        return "{}" if not node else "\n".join(_map_lines(node, 0))
    if isinstance(node, (list, tuple)):
        return "[]" if not node else "\n".join(_seq_lines(node, 0))
    return scalar(node)
