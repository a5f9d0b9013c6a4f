"""Encoding fast enough to send ~5,600 frames per simulated second, on top of the shared codec.

`Protocol.encode` (hexo_can_bridge) validates every value strictly (cantools strict=True), which
is right for the bridge's command path but costs ~2/3 of the encode time. The simulator clips
every value to its signal's DBC range itself (a saturating sensor), so the strict check can
never fail here. `SensorEncoder` therefore calls the same cantools Message objects of the same
Protocol with strict=False and applies the same two protocol conventions the Protocol applies,
through the Protocol's own pieces: the mapping's counter signal (+1 mod 256 per frame) and
`Protocol.checksum` for frames with a CRC. There is no second table of IDs, scales or ranges:
everything comes from `protocol.spec(name)`. test/sim/test_fast_codec.py proves the bytes are
identical to `Protocol.encode` for every frame the simulator sends.
"""
from __future__ import annotations

import can

from hexo_can_bridge.protocol import COUNTER_MODULO, Protocol


class SensorEncoder:
    def __init__(self, protocol: Protocol):
        self.protocol = protocol
        self._counter_signal = protocol.mapping.counter_signal
        self._checksum_signal = protocol.mapping.checksum_signal
        self._counters: dict[str, int] = {}
        self._ranges = {}
        for spec in protocol.frames:
            self._ranges[spec.name] = {s.name: (s.minimum, s.maximum) for s in spec.message.signals}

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
        data = bytearray(spec.message.encode(vals, scaling=True, strict=False))
        if spec.crc_byte is not None:
            data[spec.crc_byte] = Protocol.checksum(spec.frame_id, data, spec.crc_byte)
        return bytes(data)

    def message(self, name: str, values: dict, timestamp: float = 0.0) -> can.Message:
        return can.Message(arbitration_id=self.protocol.frame_id(name), data=self.encode(name, self.clip(name, values)),
                           is_extended_id=False, timestamp=timestamp)
