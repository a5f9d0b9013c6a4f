"""Encoding fast enough to send ~5,600 frames per simulated second, on top of the shared codec.

`Protocol.encode` (hexo_can_bridge) validates every value strictly (cantools strict=True), which
is right for the bridge's command path but costs ~2/3 of the encode time. The simulator clips
every value to its signal's DBC range itself (a saturating sensor), so the strict check can
never fail here. `SensorEncoder` therefore calls the same cantools Message objects of the same
Protocol with strict=False and applies the same two protocol conventions the Protocol applies,
through the Protocol's own pieces: the mapping's counter signal (+1 mod 256 per frame) and
`Protocol.checksum` for frames with a CRC. There is no second table of IDs, scales or ranges:
everything comes from `protocol.spec(name)`. test/sim/test_sim_core.py (test_fast_encoder_is_byte_identical_to_the_shared_codec) proves the bytes are
identical to `Protocol.encode` for every frame the simulator sends.

Frames whose signals are all byte-aligned little-endian 8/16/32-bit integers (all joint, IMU,
force and shoe frames of the HEXO DBC) skip cantools' generic bit packer: each value goes
through that signal's own cantools conversion (`signal.conversion.numeric_scaled_to_raw`, the
same rounding) and the raw integers are packed with one precompiled `struct` layout built from
the signals' start bits and lengths at start-up. Other frames use cantools' encoder.
"""
from __future__ import annotations

import struct

import can

from hexo_can_bridge.protocol import COUNTER_MODULO, Protocol


class SensorEncoder:
    def __init__(self, protocol: Protocol):
        self.protocol = protocol
        self._counter_signal = protocol.mapping.counter_signal
        self._checksum_signal = protocol.mapping.checksum_signal
        self._counters: dict[str, int] = {}
        self._ranges = {}
        self._packers: dict[str, tuple] = {}
        for spec in protocol.frames:
            self._ranges[spec.name] = {s.name: (s.minimum, s.maximum) for s in spec.message.signals}
            packer = self._struct_layout(spec)
            if packer is not None:
                self._packers[spec.name] = packer

    @staticmethod
    def _struct_layout(spec):
        """(struct.Struct, [(signal name, conversion)]) when every signal is a byte-aligned
        little-endian 8/16/32-bit integer, else None."""
        codes = {(8, False): "B", (8, True): "b", (16, False): "H", (16, True): "h", (32, False): "I", (32, True): "i"}
        sigs = sorted(spec.message.signals, key=lambda s: s.start)
        fmt, pos, order = "<", 0, []
        for s in sigs:
            code = codes.get((s.length, bool(s.is_signed)))
            if (code is None or s.start % 8 or s.byte_order != "little_endian" or s.is_float
                    or s.multiplexer_ids or s.is_multiplexer or s.start // 8 < pos):
                return None
            fmt += "x" * (s.start // 8 - pos) + code
            pos = s.start // 8 + s.length // 8
            order.append((s.name, s.conversion))
        if pos > spec.length or spec.message.is_multiplexed():
            return None
        fmt += "x" * (spec.length - pos)
        return struct.Struct(fmt), order

    def clip(self, name: str, values: dict) -> dict:
        """Values saturated to their DBC [min|max] (what a saturating sensor would report)."""
        rng = self._ranges[name]
        out = {}
        for sig, v in values.items():
            lo, hi = rng[sig]
            v = float(v)
            out[sig] = lo if v < lo else hi if v > hi else v
        return out

    def encode(self, name: str, values: dict) -> bytes:
        """Payload of frame `name`; values must already be within range (use `clip`)."""
        spec = self.protocol.spec(name)
        vals = dict(values)
        if spec.has_counter and self._counter_signal not in vals:
            c = (self._counters.get(name, -1) + 1) % COUNTER_MODULO
            self._counters[name] = c
            vals[self._counter_signal] = c
        if spec.crc_byte is not None:
            vals[self._checksum_signal] = 0
        packer = self._packers.get(name)
        if packer is not None:
            layout, order = packer
            data = bytearray(layout.pack(*[conv.numeric_scaled_to_raw(vals[sig]) for sig, conv in order]))
        else:
            data = bytearray(spec.message.encode(vals, scaling=True, strict=False))
        if spec.crc_byte is not None:
            data[spec.crc_byte] = Protocol.checksum(spec.frame_id, data, spec.crc_byte)
        return bytes(data)

    def message(self, name: str, values: dict, timestamp: float = 0.0) -> can.Message:
        return can.Message(arbitration_id=self.protocol.frame_id(name), data=self.encode(name, self.clip(name, values)),
                           is_extended_id=False, timestamp=timestamp)
