"""Schema of config/can_mapping.yaml: which DBC frame/signal feeds which ROS field.

The mapping holds names only (frames, signals, topics, frame_ids); IDs, layouts, scales and
ranges live in the DBC alone. `load_mapping` checks the structure, `check_against_dbc` checks that
every named frame and signal exists in the DBC. Both raise `MappingError` whose message names the
offending entry as a path (e.g. ``joints[2].encoder.frame``) so a hardware integrator editing the
YAML sees at once what to fix.
"""
from __future__ import annotations

import dataclasses
import pathlib
from typing import Any, Iterator

import yaml

SCHEMA_VERSION = 1


class MappingError(ValueError):
    """The mapping YAML is malformed or names something the DBC does not contain."""


@dataclasses.dataclass(frozen=True)
class FrameFields:
    """One DBC frame and the ROS-side field -> DBC signal names read from (or written to) it."""

    frame: str
    fields: dict[str, str]
    path: str  # location in the YAML, for error messages

    def signal(self, field: str) -> str:
        return self.fields[field]


@dataclasses.dataclass(frozen=True)
class JointMap:
    name: str
    encoder: FrameFields  # position, velocity
    torque: FrameFields  # effort
    command: FrameFields  # position, velocity, mode
    status: dict[str, str]  # enabled, fault: signal names in the status frame


@dataclasses.dataclass(frozen=True)
class WrenchMap:
    name: str
    topic: str
    frame_id: str
    force: FrameFields  # x, y, z
    torque: FrameFields  # x, y, z


@dataclasses.dataclass(frozen=True)
class Mapping:
    bitrate: int
    max_load: float
    counter_signal: str
    checksum_signal: str
    joints: tuple[JointMap, ...]
    joint_state_topic: str
    joint_state_frame_id: str
    imu_topic: str
    imu_frame_id: str
    imu: dict[str, FrameFields]  # linear_acceleration, angular_velocity, orientation
    wrenches: tuple[WrenchMap, ...]
    shoes_topic: str
    shoes_frame_id: str
    shoes: dict[str, FrameFields]  # left, right -> heel, forefoot
    status_topic: str
    status: dict[str, FrameFields]  # status, heartbeat, fault
    reference_topic: str
    safe_stop: FrameFields  # reason
    source: str = "<mapping>"

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    def frame_groups(self) -> Iterator[FrameFields]:
        """Every FrameFields of the mapping (for validation against the DBC)."""
        for j in self.joints:
            yield j.encoder
            yield j.torque
            yield j.command
        yield from self.imu.values()
        for w in self.wrenches:
            yield w.force
            yield w.torque
        yield from self.shoes.values()
        yield from self.status.values()
        yield self.safe_stop


# ----------------------------------------------------------------------------------- parsing

def _get(node: Any, key: str, path: str, kind: type | tuple = str) -> Any:
    if not isinstance(node, dict):
        raise MappingError(f"{path}: expected a mapping (key: value), got {type(node).__name__}")
    if key not in node:
        raise MappingError(f"{path}.{key}: required key missing".lstrip("."))
    value = node[key]
    if not isinstance(value, kind) or isinstance(value, bool) and kind is not bool:
        want = kind.__name__ if isinstance(kind, type) else "/".join(k.__name__ for k in kind)
        raise MappingError(f"{path}.{key}: expected {want}, got {value!r}".lstrip("."))
    return value


def _frame_fields(node: Any, path: str, required: tuple[str, ...]) -> FrameFields:
    frame = _get(node, "frame", path)
    fields = {}
    for field in required:
        fields[field] = _get(node, field, path)
    extra = set(node) - set(required) - {"frame"}
    if extra:
        raise MappingError(f"{path}: unknown key(s) {sorted(extra)}; expected frame + {list(required)}")
    return FrameFields(frame=frame, fields=fields, path=path)


def parse_mapping(doc: Any, source: str = "<mapping>") -> Mapping:
    """Build a Mapping from the parsed YAML document, raising MappingError on any structural fault."""
    if not isinstance(doc, dict):
        raise MappingError(f"{source}: top level must be a mapping, got {type(doc).__name__}")
    version = _get(doc, "schema_version", "", int)
    if version != SCHEMA_VERSION:
        raise MappingError(f"schema_version: {version} not supported (this bridge reads {SCHEMA_VERSION})")
    bus = _get(doc, "bus", "", dict)
    bitrate = _get(bus, "bitrate", "bus", int)
    max_load = float(_get(bus, "max_load", "bus", (int, float)))
    if bitrate <= 0:
        raise MappingError(f"bus.bitrate: must be > 0, got {bitrate}")
    if not 0.0 < max_load <= 1.0:
        raise MappingError(f"bus.max_load: must be in (0, 1], got {max_load}")

    joints_node = _get(doc, "joints", "", list)
    if not joints_node:
        raise MappingError("joints: at least one joint is required")
    joints = []
    for i, jn in enumerate(joints_node):
        p = f"joints[{i}]"
        status_node = _get(jn, "status", p, dict)
        joints.append(JointMap(
            name=_get(jn, "name", p),
            encoder=_frame_fields(_get(jn, "encoder", p, dict), p + ".encoder", ("position", "velocity")),
            torque=_frame_fields(_get(jn, "torque", p, dict), p + ".torque", ("effort",)),
            command=_frame_fields(_get(jn, "command", p, dict), p + ".command", ("position", "velocity", "mode")),
            status={k: _get(status_node, k, p + ".status") for k in ("enabled", "fault")},
        ))
    names = [j.name for j in joints]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise MappingError(f"joints: duplicate joint name(s) {dupes}")

    js = _get(doc, "joint_state", "", dict)
    imu = _get(doc, "imu", "", dict)
    imu_groups = {
        "linear_acceleration": _frame_fields(_get(imu, "linear_acceleration", "imu", dict), "imu.linear_acceleration", ("x", "y", "z")),
        "angular_velocity": _frame_fields(_get(imu, "angular_velocity", "imu", dict), "imu.angular_velocity", ("x", "y", "z")),
        "orientation": _frame_fields(_get(imu, "orientation", "imu", dict), "imu.orientation", ("w", "x", "y", "z")),
    }
    wrenches = []
    for i, wn in enumerate(_get(doc, "wrenches", "", list)):
        p = f"wrenches[{i}]"
        wrenches.append(WrenchMap(
            name=_get(wn, "name", p), topic=_get(wn, "topic", p), frame_id=_get(wn, "frame_id", p),
            force=_frame_fields(_get(wn, "force", p, dict), p + ".force", ("x", "y", "z")),
            torque=_frame_fields(_get(wn, "torque", p, dict), p + ".torque", ("x", "y", "z")),
        ))
    shoes = _get(doc, "shoes", "", dict)
    shoe_groups = {side: _frame_fields(_get(shoes, side, "shoes", dict), "shoes." + side, ("heel", "forefoot"))
                   for side in ("left", "right")}
    st = _get(doc, "status", "", dict)
    status_groups = {
        "status": _frame_fields(_get(st, "status", "status", dict), "status.status",
                                ("mode", "battery_voltage", "temperature", "command_timeouts")),
        "heartbeat": _frame_fields(_get(st, "heartbeat", "status", dict), "status.heartbeat", ("state",)),
        "fault": _frame_fields(_get(st, "fault", "status", dict), "status.fault", ("code", "joint")),
    }
    ref = _get(doc, "reference", "", dict)
    return Mapping(
        bitrate=bitrate, max_load=max_load,
        counter_signal=_get(doc, "sequence_counter_signal", ""),
        checksum_signal=_get(doc, "checksum_signal", ""),
        joints=tuple(joints),
        joint_state_topic=_get(js, "topic", "joint_state"), joint_state_frame_id=_get(js, "frame_id", "joint_state"),
        imu_topic=_get(imu, "topic", "imu"), imu_frame_id=_get(imu, "frame_id", "imu"), imu=imu_groups,
        wrenches=tuple(wrenches),
        shoes_topic=_get(shoes, "topic", "shoes"), shoes_frame_id=_get(shoes, "frame_id", "shoes"), shoes=shoe_groups,
        status_topic=_get(st, "topic", "status"), status=status_groups,
        reference_topic=_get(ref, "topic", "reference"),
        safe_stop=_frame_fields(_get(doc, "safe_stop", "", dict), "safe_stop", ("reason",)),
        source=source,
    )


def load_mapping(path: str | pathlib.Path) -> Mapping:
    """Read and structurally validate a mapping YAML file."""
    path = pathlib.Path(path)
    try:
        doc = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise MappingError(f"cannot read mapping file {path}: {exc}") from exc
    except yaml.YAMLError as exc:
        raise MappingError(f"{path}: not valid YAML: {exc}") from exc
    try:
        return parse_mapping(doc, source=str(path))
    except MappingError as exc:
        raise MappingError(f"{path}: {exc}") from None


def check_against_dbc(mapping: Mapping, db) -> None:
    """Every frame and signal the mapping names must exist in the cantools database `db`."""
    names = {m.name for m in db.messages}
    for group in mapping.frame_groups():
        if group.frame not in names:
            raise MappingError(f"{mapping.source}: {group.path}.frame: frame {group.frame!r} is not in the DBC "
                               f"(known frames: {', '.join(sorted(names))})")
        msg = db.get_message_by_name(group.frame)
        signals = {s.name for s in msg.signals}
        for field, sig in group.fields.items():
            if sig not in signals:
                raise MappingError(f"{mapping.source}: {group.path}.{field}: signal {sig!r} is not in frame "
                                   f"{group.frame} (signals: {', '.join(sorted(signals))})")
    status = db.get_message_by_name(mapping.status["status"].frame)
    status_signals = {s.name for s in status.signals}
    for i, j in enumerate(mapping.joints):
        for field, sig in j.status.items():
            if sig not in status_signals:
                raise MappingError(f"{mapping.source}: joints[{i}].status.{field}: signal {sig!r} is not in frame "
                                   f"{status.name} (signals: {', '.join(sorted(status_signals))})")
    baud = db.dbc.attributes.get("Baudrate") if db.dbc is not None else None
    if baud is not None and int(baud.value) != mapping.bitrate:
        raise MappingError(f"{mapping.source}: bus.bitrate {mapping.bitrate} disagrees with the DBC Baudrate "
                           f"attribute {baud.value}")
