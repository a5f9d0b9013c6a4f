"""Check Foxglove message paths against ros2msg schemas (the text our bags and endpoint carry).

A Foxglove panel names its data with a *message path*: ``/topic{filter}.field[index].field.@modifier``
(https://docs.foxglove.dev/docs/visualization/message-path-syntax). Foxglove silently shows
nothing for a path that does not exist, so the layout's paths are checked here against the very
schema text (``ros2msg``) a bag carries in its MCAP Schema records.

    schemas = SchemaSet.from_definitions({"/hexo/status": ("hexo_msgs/msg/ExoStatus", text)})
    schemas.resolve("/hexo/status.safe_stop_active")       # -> FieldType("bool", array=False)
    schemas.resolve("/hexo/gait_phase{leg==\"left\"}.phase")  # filters are checked too

Supported syntax (what our layout uses): a topic, optional ``{a.b==literal}`` filters after the
topic or any field, ``.field`` steps, ``[N]`` / ``[:]`` / ``[a:b]`` on arrays, and a trailing
``.@modifier``. :class:`PathError` names the path, the step and the fields that exist there.
Pure Python (no rclpy, no foxglove).
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field

from hexo_common.topics import DIAGNOSTICS

SEPARATOR = "=" * 80
NUMERIC = frozenset({"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
                     "int32", "uint32", "int64", "uint64"})
PRIMITIVES = NUMERIC | {"string", "wstring"}
# Foxglove's modifiers (https://docs.foxglove.dev/docs/visualization/message-path-syntax#modifiers).
MODIFIERS = frozenset({"abs", "acos", "asin", "atan", "ceil", "cos", "degrees", "delta", "derivative", "floor",
                       "log", "log10", "log1p", "log2", "negative", "radians", "rad2deg", "deg2rad", "round",
                       "sign", "sin", "sqrt", "tan", "trunc", "timestamp"})
_BUILTIN_TIME = {"time": "builtin_interfaces/Time", "duration": "builtin_interfaces/Duration"}


class PathError(ValueError):
    """A message path that does not resolve in the schema (the text says where and why)."""


class SchemaError(ValueError):
    """A ros2msg definition text that cannot be parsed."""


@dataclass(frozen=True)
class FieldType:
    """The type a path step lands on: a primitive name or 'pkg/Type', and whether it is an array."""

    name: str
    array: bool = False
    many: bool = False   # after a slice [:]: the path yields one value per element

    @property
    def primitive(self) -> bool:
        return self.name in PRIMITIVES

    @property
    def numeric(self) -> bool:
        return self.name in NUMERIC


def _canonical(type_name: str, package: str) -> str:
    """'pkg/Type' for 'pkg/msg/Type', 'pkg/Type' or a bare 'Type' of `package`."""
    if type_name in _BUILTIN_TIME:
        return _BUILTIN_TIME[type_name]
    parts = type_name.split("/")
    if len(parts) == 3:
        return f"{parts[0]}/{parts[2]}"
    if len(parts) == 2:
        return type_name
    if type_name == "Header":
        return "std_msgs/Header"
    return f"{package}/{type_name}"


_CONSTANT = re.compile(r"^\s*[A-Za-z][A-Za-z0-9_/]*(<=\d+)?\s+[A-Za-z][A-Za-z0-9_]*\s*=")
_FIELD = re.compile(r"^([A-Za-z][A-Za-z0-9_/]*)(<=\d+)?(\[(<=)?\d*\])?\s+([A-Za-z][A-Za-z0-9_]*)(\s+.*)?$")


def parse_msg(text: str, package: str) -> dict[str, FieldType]:
    """Fields of one .msg text ({name: FieldType}, constants skipped); SchemaError on a bad line."""
    fields: dict[str, FieldType] = {}
    for lineno, raw in enumerate(text.splitlines(), 1):
        if _CONSTANT.match(raw):
            continue  # a constant ("uint8 HOLD=1", "string S = 'a#b'"): not a field of the message
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        match = _FIELD.match(line)
        if match is None:
            raise SchemaError(f"line {lineno} {raw!r} is not a field")
        base, _bound, array, _b, name, rest = match.groups()
        if base not in PRIMITIVES:
            base = _canonical(base, package)
        fields[name] = FieldType(base, array is not None)
    return fields


@dataclass
class SchemaSet:
    """Per topic its root type, and every type's fields, from ros2msg schema texts."""

    topics: dict[str, str] = field(default_factory=dict)
    types: dict[str, dict[str, FieldType]] = field(default_factory=dict)

    def add(self, topic: str, type_name: str, text: str) -> None:
        """Register a topic of type `type_name` ('pkg/msg/Type') with its full ros2msg schema text."""
        root = _canonical(type_name, type_name.split("/")[0])
        self.topics[topic] = root
        sections = text.split("\n" + SEPARATOR + "\n")
        for i, section in enumerate(sections):
            if i == 0:
                name, body = root, section
            else:
                header, _, body = section.partition("\n")
                if not header.startswith("MSG: "):
                    raise SchemaError(f"schema of {topic}: section {i} starts with {header!r}, not 'MSG: pkg/Type'")
                name = _canonical(header[5:].strip(), root.split("/")[0])
            self.types.setdefault(name, parse_msg(body, name.split("/")[0]))

    @classmethod
    def from_definitions(cls, definitions: dict[str, tuple[str, str]]) -> "SchemaSet":
        out = cls()
        for topic, (type_name, text) in definitions.items():
            out.add(topic, type_name, text)
        return out

    # ------------------------------------------------------------------ resolving
    def _fields(self, type_name: str, path: str) -> dict[str, FieldType]:
        try:
            return self.types[type_name]
        except KeyError:
            raise PathError(f"{path}: type {type_name} has no definition in the schema") from None

    def _walk(self, type_name: str, names: list[str], path: str) -> FieldType:
        current = FieldType(type_name)
        for name in names:
            if current.primitive or current.array:
                raise PathError(f"{path}: cannot take field {name!r} of {current.name}{'[]' if current.array else ''}")
            fields = self._fields(current.name, path)
            if name not in fields:
                raise PathError(f"{path}: {current.name} has no field {name!r} (fields: {', '.join(fields)})")
            current = fields[name]
        return current

    def _check_filter(self, ftype: FieldType, expr: str, path: str) -> None:
        match = re.fullmatch(r"\s*([A-Za-z_][A-Za-z0-9_.]*)\s*(==|!=|<=|>=|<|>)\s*(.+?)\s*", expr)
        if match is None:
            raise PathError(f"{path}: filter {{{expr}}} is not 'field==literal'")
        target = self._walk(ftype.name, match.group(1).split("."), path)
        literal = match.group(3)
        is_string = literal[:1] in "\"'"
        if is_string and target.name not in ("string", "wstring"):
            raise PathError(f"{path}: filter compares {target.name} field {match.group(1)!r} with a string")
        if not is_string and not target.numeric:
            raise PathError(f"{path}: filter compares {target.name} field {match.group(1)!r} with {literal}")
        if not is_string:
            try:
                float(literal)
            except ValueError:
                if literal not in ("true", "false"):
                    raise PathError(f"{path}: filter literal {literal!r} is neither a string nor a number") from None

    def resolve(self, path: str) -> FieldType:
        """The type the path ends on; PathError names what does not exist."""
        match = re.match(r"^(/[A-Za-z0-9_/~]*?)(?=[.{\[]|$)", path)
        if match is None:
            raise PathError(f"{path!r} does not start with a topic name")
        topic = match.group(1)
        if topic not in self.topics:
            raise PathError(f"{path}: topic {topic} is not in the bag (topics: {', '.join(sorted(self.topics))})")
        current = FieldType(self.topics[topic])
        rest = path[len(topic):]
        token = re.compile(r"\{([^}]*)\}|\[(-?\d+|-?\d*:-?\d*)\]|\.@([A-Za-z0-9_]+)$|\.([A-Za-z][A-Za-z0-9_]*)")
        pos = 0
        while pos < len(rest):
            m = token.match(rest, pos)
            if m is None:
                raise PathError(f"{path}: cannot parse {rest[pos:]!r}")
            filt, index, modifier, name = m.groups()
            if filt is not None:
                if current.primitive:
                    raise PathError(f"{path}: filter on the primitive {current.name}")
                self._check_filter(FieldType(current.name), filt, path)
            elif index is not None:
                if not current.array:
                    raise PathError(f"{path}: [{index}] on {current.name}, which is not an array")
                # [N] picks one element; [a:b] one value per element (Foxglove plots each)
                current = FieldType(current.name, many=current.many or ":" in index)
            elif modifier is not None:
                if modifier not in MODIFIERS:
                    raise PathError(f"{path}: unknown modifier @{modifier}")
                if not current.numeric:
                    raise PathError(f"{path}: modifier @{modifier} on non-numeric {current.name}")
            else:
                if current.array:
                    raise PathError(f"{path}: cannot take field {name!r} of {current.name}[] "
                                    f"(index it first: [N] or [:])")
                found = self._walk(current.name, [name], path)
                current = FieldType(found.name, found.array, current.many)
            pos = m.end()
        return current

    def topic_of(self, path: str) -> str:
        match = re.match(r"^(/[A-Za-z0-9_/~]*?)(?=[.{\[]|$)", path)
        return match.group(1) if match else ""


def layout_paths(layout: dict) -> list[tuple[str, str]]:
    """Every (panel type, message path or topic) a Foxglove layout JSON refers to.

    Walks the layout's content tree: Plot and StateTransitions ``paths[].value`` (and
    ``timestampPath``/``xValuePath``), Indicator/Gauge ``path``, RawMessages ``topicPath``,
    DiagnosticsDetail/Summary topics (``topicToRender``, default /diagnostics).
    """
    out: list[tuple[str, str]] = []

    def visit(node):
        if isinstance(node, list):
            for item in node:
                visit(item)
            return
        if not isinstance(node, dict):
            return
        if node.get("type") == "panel":
            kind = node.get("panelType", "")
            config = node.get("config") or {}
            for series in config.get("paths") or []:
                for key in ("value", "timestampPath", "xValuePath"):
                    if series.get(key):
                        out.append((kind, series[key]))
            for key in ("path", "topicPath"):
                if config.get(key):
                    out.append((kind, config[key]))
            if kind in ("DiagnosticsSummary", "DiagnosticsDetail"):
                out.append((kind, config.get("topicToRender") or DIAGNOSTICS))
        for value in node.values():
            visit(value)

    visit(layout.get("content"))
    return out
