"""The HEXO bus protocol as data: encode/decode every frame through cantools from the DBC.

`Protocol` is the one codec the bridge and the simulator share. It knows nothing the DBC and the
mapping YAML do not say: frame IDs, lengths, scales, offsets and valid ranges come from the DBC;
which frame is which joint/sensor comes from the mapping. Two protocol conventions are implemented
here because a DBC cannot express them:

* sequence counter: a signal named ``mapping.counter_signal`` is a rolling 8-bit counter; `encode`
  fills it automatically (per frame, +1 mod 256) unless the caller passes it.
* checksum: a signal named ``mapping.checksum_signal`` (8 bit, byte aligned) is CRC-8 SAE J1850
  (poly 0x1D, init 0xFF, xor-out 0xFF) over the 11-bit identifier as two big-endian bytes followed
  by every other payload byte. Including the identifier means a payload delivered under the
  wrong joint's ID is rejected too. `encode` fills it, `decode` verifies it.

Decoding is strict because a bad value must never reach a motor or a topic: unknown ID, wrong
DLC, a physical value outside the DBC's [min|max] (the protocol's "invalid" marker, e.g. raw
-32768) and a wrong CRC each raise their own `FrameError` subclass, which the health monitor counts.
"""
from __future__ import annotations

import dataclasses
import math
import os
import pathlib
from typing import Iterable, Mapping as TMapping

import cantools

from hexo_common.config_paths import ConfigNotFoundError, config_file

from .mapping import Mapping, MappingError, check_against_dbc, load_mapping

HLC_NODE = "HLC"  # the DBC node name of the high-level controller (this stack)
COUNTER_MODULO = 256


# -------------------------------------------------------------------------------- errors

class FrameError(ValueError):
    """A received frame that must not become a published value. `kind` keys the health counters."""

    kind = "decode_error"


class UnknownFrameError(FrameError):
    kind = "unknown_id"


class DlcError(FrameError):
    kind = "wrong_dlc"


class RangeError(FrameError):
    kind = "out_of_range"


class ChecksumError(FrameError):
    kind = "bad_checksum"


class EncodeError(ValueError):
    """A value that must not be sent (NaN, outside the DBC range, unknown frame/signal)."""


# ------------------------------------------------------------------------------- CRC-8

def _crc8_table(poly: int = 0x1D) -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_CRC8_TABLE = _crc8_table()


def crc8_sae_j1850(data: Iterable[int]) -> int:
    """CRC-8 SAE J1850 (poly 0x1D, init 0xFF, xor-out 0xFF); check value of b"123456789" is 0x4B."""
    crc = 0xFF
    for b in data:
        crc = _CRC8_TABLE[crc ^ b]
    return crc ^ 0xFF


# ------------------------------------------------------------------------------ defaults

def default_dbc_path() -> pathlib.Path:
    """The installed config/hexo.dbc (hexo_common.config_paths.config_file's rule)."""
    return config_file("hexo_can_bridge", "hexo.dbc")


def default_mapping_path() -> pathlib.Path:
    """The installed config/can_mapping.yaml (hexo_common.config_paths.config_file's rule)."""
    return config_file("hexo_can_bridge", "can_mapping.yaml")


# ------------------------------------------------------------------------------ codec

@dataclasses.dataclass(frozen=True)
class FrameSpec:
    """What the codec precomputes per frame (derived from the DBC, never written by hand)."""

    name: str
    frame_id: int
    length: int
    cycle_time_s: float | None  # GenMsgCycleTime, None for frames without one
    senders: tuple[str, ...]
    send_type: str  # GenMsgSendType: "Cyclic" frames are expected every cycle, others only while active
    message: cantools.database.can.Message
    ranges: tuple[tuple[str, float, float], ...]  # (signal, lo, hi) with half-LSB tolerance
    has_counter: bool
    crc_byte: int | None  # payload byte index of the checksum signal


@dataclasses.dataclass(frozen=True)
class Decoded:
    name: str
    values: dict[str, float]  # physical values, DBC units
    counter: int | None


class Protocol:
    """Codec for one DBC + mapping pair. Thread-compatible: only `encode`'s counters are state."""

    def __init__(self, db, mapping: Mapping, dbc_path: str | os.PathLike = "<dbc>"):
        self.db = db
        self.mapping = mapping
        self.dbc_path = str(dbc_path)
        check_against_dbc(mapping, db)
        self._by_name: dict[str, FrameSpec] = {}
        self._by_id: dict[int, FrameSpec] = {}
        for msg in db.messages:
            if msg.is_extended_frame:
                raise MappingError(f"{dbc_path}: frame {msg.name} uses an extended ID; the HEXO bus is 11-bit")
            spec = self._make_spec(msg)
            self._by_name[msg.name] = spec
            self._by_id[msg.frame_id] = spec
        self._tx_counter: dict[str, int] = {}
        self._joint_by_command_id = {self.frame_id(j.command.frame): j for j in mapping.joints}

    def _make_spec(self, msg) -> FrameSpec:
        ranges = []
        crc_byte = None
        for s in msg.signals:
            lo = s.minimum if s.minimum is not None else -math.inf
            hi = s.maximum if s.maximum is not None else math.inf
            tol = abs(s.scale) / 2.0
            ranges.append((s.name, lo - tol, hi + tol))
            if s.name == self.mapping.checksum_signal:
                if s.length != 8 or s.start % 8 != 0 or s.byte_order != "little_endian" or s.is_signed:
                    raise MappingError(f"{self.dbc_path}: {msg.name}.{s.name}: the checksum must be an unsigned, "
                                       f"byte-aligned 8-bit little-endian signal")
                crc_byte = s.start // 8
        cycle = msg.cycle_time / 1000.0 if msg.cycle_time else None
        return FrameSpec(name=msg.name, frame_id=msg.frame_id, length=msg.length, cycle_time_s=cycle,
                         senders=tuple(msg.senders), send_type=str(msg.send_type or "Cyclic"), message=msg, ranges=tuple(ranges),
                         has_counter=any(s.name == self.mapping.counter_signal for s in msg.signals),
                         crc_byte=crc_byte)

    # -------------------------------------------------------------- construction
    @classmethod
    def load(cls, dbc_path: str | os.PathLike | None = None, mapping_path: str | os.PathLike | None = None) -> "Protocol":
        """Load the DBC (strict cantools parse) and the mapping; defaults are the installed config."""
        try:
            dbc_path = pathlib.Path(dbc_path) if dbc_path else default_dbc_path()
            mapping_path = pathlib.Path(mapping_path) if mapping_path else default_mapping_path()
        except ConfigNotFoundError as exc:
            raise MappingError(str(exc)) from None
        try:
            db = cantools.database.load_file(str(dbc_path), strict=True)
        except FileNotFoundError as exc:
            raise MappingError(f"DBC file not found: {dbc_path}") from exc
        except Exception as exc:  # cantools raises several parser error types
            raise MappingError(f"{dbc_path}: cannot load DBC: {exc}") from exc
        return cls(db, load_mapping(mapping_path), dbc_path)

    # -------------------------------------------------------------- lookup
    @property
    def frames(self) -> tuple[FrameSpec, ...]:
        return tuple(sorted(self._by_name.values(), key=lambda s: s.frame_id))

    def spec(self, name: str) -> FrameSpec:
        try:
            return self._by_name[name]
        except KeyError:
            raise EncodeError(f"frame {name!r} is not in {self.dbc_path}") from None

    def spec_by_id(self, frame_id: int) -> FrameSpec | None:
        return self._by_id.get(frame_id)

    def frame_id(self, name: str) -> int:
        return self.spec(name).frame_id

    def cycle_time(self, name: str) -> float | None:
        """Nominal period in seconds (GenMsgCycleTime), None when the DBC gives none."""
        return self.spec(name).cycle_time_s

    def received_frames(self) -> tuple[FrameSpec, ...]:
        """Frames the high-level controller receives (not sent by the HLC node)."""
        return tuple(s for s in self.frames if HLC_NODE not in s.senders)

    def sent_frames(self) -> tuple[FrameSpec, ...]:
        return tuple(s for s in self.frames if HLC_NODE in s.senders)

    def signal_range(self, frame: str, signal: str) -> tuple[float, float]:
        """(minimum, maximum) of a signal as written in the DBC."""
        s = self.spec(frame).message.get_signal_by_name(signal)
        if s.minimum is None or s.maximum is None:  # cantools: None when the DBC gives none
            raise MappingError(f"{self.dbc_path}: {frame}.{signal} has no [minimum|maximum] range")
        return s.minimum, s.maximum

    def signal_scale(self, frame: str, signal: str) -> float:
        """The quantization step (DBC scale) of a signal, in its unit."""
        return self.spec(frame).message.get_signal_by_name(signal).scale

    # -------------------------------------------------------------- encode
    def encode(self, name: str, values: TMapping[str, float]) -> bytes:
        """Payload of frame `name` from physical values; counter and CRC are filled when present.

        Raises EncodeError for NaN/inf, values outside the DBC range, missing or unknown signals.
        """
        spec = self.spec(name)
        vals = dict(values)
        for sig, v in vals.items():
            if isinstance(v, float) and not math.isfinite(v):
                raise EncodeError(f"{name}.{sig}: value {v} is not finite")
        if spec.has_counter and self.mapping.counter_signal not in vals:
            c = self._tx_counter.get(name, -1) + 1
            self._tx_counter[name] = c % COUNTER_MODULO
            vals[self.mapping.counter_signal] = self._tx_counter[name]
        if spec.crc_byte is not None:
            vals[self.mapping.checksum_signal] = 0
        try:
            data = bytearray(spec.message.encode(vals, scaling=True, strict=True))
        except Exception as exc:  # cantools EncodeError / KeyError for missing signals
            raise EncodeError(f"{name}: cannot encode {vals}: {exc}") from exc
        if spec.crc_byte is not None:
            data[spec.crc_byte] = self.checksum(spec.frame_id, data, spec.crc_byte)
        return bytes(data)

    def encode_message(self, name: str, values: TMapping[str, float], timestamp: float = 0.0):
        """A python-can Message of frame `name` (standard 11-bit ID)."""
        import can

        return can.Message(arbitration_id=self.frame_id(name), data=self.encode(name, values),
                           is_extended_id=False, timestamp=timestamp)

    @staticmethod
    def checksum(frame_id: int, data: bytes | bytearray, crc_byte: int) -> int:
        payload = bytes(data[:crc_byte]) + bytes(data[crc_byte + 1:])
        return crc8_sae_j1850(frame_id.to_bytes(2, "big") + payload)

    # -------------------------------------------------------------- decode
    def decode(self, frame_id: int, data: bytes | bytearray, is_extended_id: bool = False) -> Decoded:
        """Physical values of one received frame, or a FrameError saying why it is unusable."""
        spec = None if is_extended_id else self._by_id.get(frame_id)
        if spec is None:
            raise UnknownFrameError(f"unknown CAN ID 0x{frame_id:X}{' (extended)' if is_extended_id else ''}")
        if len(data) != spec.length:
            raise DlcError(f"{spec.name} (0x{frame_id:X}): DLC {len(data)}, DBC says {spec.length}")
        try:
            # cantools annotates decode() with the union of all its modes (containers, choice names);
            # without decode_choices/decode_containers it returns {signal: number}, and takes a bytearray.
            values: dict[str, float] = spec.message.decode(  # type: ignore[assignment]
                data, decode_choices=False, scaling=True)  # type: ignore[arg-type]
        except Exception as exc:
            raise FrameError(f"{spec.name} (0x{frame_id:X}): {exc}") from exc
        for sig, lo, hi in spec.ranges:
            v = values[sig]
            if not lo <= v <= hi:
                raise RangeError(f"{spec.name}.{sig} = {v} outside the DBC range")
        if spec.crc_byte is not None and data[spec.crc_byte] != self.checksum(frame_id, data, spec.crc_byte):
            raise ChecksumError(f"{spec.name} (0x{frame_id:X}): CRC mismatch")
        counter = values.get(self.mapping.counter_signal) if spec.has_counter else None
        return Decoded(spec.name, values, None if counter is None else int(counter))

    def decode_message(self, msg) -> Decoded:
        return self.decode(msg.arbitration_id, msg.data, msg.is_extended_id)

    # -------------------------------------------------------------- joint helpers (sim + bridge)
    def joint(self, name: str):
        for j in self.mapping.joints:
            if j.name == name:
                return j
        raise EncodeError(f"unknown joint {name!r}; the mapping has {list(self.mapping.joint_names)}")

    def encode_command(self, joint: str, position: float, velocity: float, mode: int = 0) -> tuple[int, bytes]:
        """(frame_id, payload) of the command frame of `joint` (rad, rad/s, DBC mode value)."""
        cmd = self.joint(joint).command
        payload = self.encode(cmd.frame, {cmd.signal("position"): position, cmd.signal("velocity"): velocity,
                                          cmd.signal("mode"): mode})
        return self.frame_id(cmd.frame), payload

    def decode_command(self, frame_id: int, data: bytes) -> tuple[str, float, float, int, int | None] | None:
        """(joint, position, velocity, mode, counter) if `frame_id` is a command frame, else None.

        Raises FrameError for a malformed command frame (wrong DLC, range, CRC).
        """
        j = self._joint_by_command_id.get(frame_id)
        if j is None:
            return None
        d = self.decode(frame_id, data)
        c = j.command
        return (j.name, d.values[c.signal("position")], d.values[c.signal("velocity")],
                int(d.values[c.signal("mode")]), d.counter)

    def encode_joint_sensors(self, joint: str, position: float, velocity: float, effort: float) -> list[tuple[int, bytes]]:
        """[(id, payload)] of the encoder and torque frames of `joint` (rad, rad/s, Nm)."""
        j = self.joint(joint)
        enc, trq = j.encoder, j.torque
        return [
            (self.frame_id(enc.frame), self.encode(enc.frame, {enc.signal("position"): position,
                                                              enc.signal("velocity"): velocity})),
            (self.frame_id(trq.frame), self.encode(trq.frame, {trq.signal("effort"): effort})),
        ]

    def encode_safe_stop(self, reason: int | str) -> tuple[int, bytes]:
        """(frame_id, payload) of the safe-stop command; `reason` is a value or its DBC choice name."""
        ss = self.mapping.safe_stop
        value = self.choice_value(ss.frame, ss.signal("reason"), reason) if isinstance(reason, str) else reason
        return self.frame_id(ss.frame), self.encode(ss.frame, {ss.signal("reason"): value})

    def choice_value(self, frame: str, signal: str, choice: str) -> int:
        """Numeric value of a DBC value-table entry (VAL_), e.g. ('HLC_SAFE_STOP', 'reason', 'OPERATOR')."""
        sig = self.spec(frame).message.get_signal_by_name(signal)
        for value, label in (sig.choices or {}).items():
            if str(label) == choice:
                return int(value)
        raise EncodeError(f"{frame}.{signal}: no value-table entry {choice!r} (have {list((sig.choices or {}).values())})")

    def choice_name(self, frame: str, signal: str, value: int) -> str:
        sig = self.spec(frame).message.get_signal_by_name(signal)
        label = sig.choices.get(int(value)) if sig.choices else None
        return str(label) if label is not None else str(int(value))
