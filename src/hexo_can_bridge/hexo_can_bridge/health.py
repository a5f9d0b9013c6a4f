"""Bus health bookkeeping of the bridge: per-frame rates, counters, staleness, diagnostics.

Everything bad the bridge sees (unknown IDs, wrong DLC, out-of-range values, CRC errors, error
frames, bus-off, kernel drops, reopen attempts, counter gaps) is counted here, logged through a
throttled logger, and turned into ROS-free `DiagStatus` records that the node converts to
diagnostic_msgs/DiagnosticArray. A frame is stale when no valid frame of it has been received for
more than max(`stale_timeout`, 2.5 x its DBC cycle time) (s; why: docs/decisions.md, "Stale
frames: max(stale_timeout, 2.5 cycles)"). Only frames the DBC marks "Cyclic" are expected, event
frames (faults, safe-stop) are not.
"""
from __future__ import annotations

import collections
import dataclasses
import threading
import time
from typing import Callable

from .protocol import COUNTER_MODULO, Protocol

OK, WARN, ERROR, STALE = 0, 1, 2, 3  # diagnostic_msgs/DiagnosticStatus levels

STALE_CYCLES = 2.5     # a cyclic frame is stale after this many of its periods (at least stale_timeout)

# SocketCAN error-frame class bits (linux/can/error.h), for describing error frames.
CAN_ERR_TX_TIMEOUT = 0x001
CAN_ERR_LOSTARB = 0x002
CAN_ERR_CRTL = 0x004
CAN_ERR_PROT = 0x008
CAN_ERR_TRX = 0x010
CAN_ERR_ACK = 0x020
CAN_ERR_BUSOFF = 0x040
CAN_ERR_BUSERROR = 0x080
CAN_ERR_RESTARTED = 0x100
CAN_ERR_CRTL_RX_WARNING = 0x04
CAN_ERR_CRTL_TX_WARNING = 0x08
CAN_ERR_CRTL_RX_PASSIVE = 0x10
CAN_ERR_CRTL_TX_PASSIVE = 0x20
CAN_ERR_CRTL_RX_OVERFLOW = 0x01


def bus_state_from_error_frame(arbitration_id: int, data: bytes, current: str) -> str:
    """New bus state implied by a SocketCAN error frame ("active", "warning", "passive", "bus_off")."""
    if arbitration_id & CAN_ERR_BUSOFF:
        return "bus_off"
    if arbitration_id & CAN_ERR_RESTARTED:
        return "active"
    if arbitration_id & CAN_ERR_CRTL and len(data) > 1:
        ctrl = data[1]
        if ctrl & (CAN_ERR_CRTL_RX_PASSIVE | CAN_ERR_CRTL_TX_PASSIVE):
            return "passive"
        if ctrl & (CAN_ERR_CRTL_RX_WARNING | CAN_ERR_CRTL_TX_WARNING):
            return "warning"
    return current


class TopCounter:
    """A Counter of bounded size: at most `top` keys are reported, with the rest in `others`.

    Up to 4 x `top` keys are tracked; beyond that the table is pruned to its `top` largest counts
    and the pruned counts move to `others` (so sum(counts) + others == every event counted, and
    memory and reporting cost stay bounded whatever keys arrive, e.g. 200k distinct unknown IDs)."""

    def __init__(self, top: int = 16):
        if top < 1:
            raise ValueError(f"TopCounter needs top >= 1, got {top}")
        self.top = int(top)
        self.counts: dict = {}
        self.others = 0

    def add(self, key, n: int = 1) -> None:
        self.counts[key] = self.counts.get(key, 0) + n
        if len(self.counts) > 4 * self.top:
            keep = sorted(self.counts.items(), key=lambda kv: -kv[1])
            self.counts = dict(keep[:self.top])
            self.others += sum(v for _, v in keep[self.top:])

    def __getitem__(self, key) -> int:
        return self.counts.get(key, 0)

    def __len__(self) -> int:
        return len(self.counts)

    def __bool__(self) -> bool:
        return bool(self.counts) or self.others > 0

    def total(self) -> int:
        return sum(self.counts.values()) + self.others

    def most_common(self) -> list:
        """The `top` largest (key, count), largest first."""
        return sorted(self.counts.items(), key=lambda kv: (-kv[1], str(kv[0])))[:self.top]

    def hidden(self) -> int:
        """Events not among most_common() (pruned earlier or beyond the top)."""
        return self.total() - sum(v for _, v in self.most_common())

    def text(self) -> str:
        shown = [f"{k}:{v}" for k, v in self.most_common()]
        if self.hidden():
            shown.append(f"others:{self.hidden()}")
        return ", ".join(shown) or "none"


@dataclasses.dataclass
class DiagStatus:
    """ROS-free image of diagnostic_msgs/DiagnosticStatus."""

    level: int
    name: str
    message: str
    hardware_id: str = ""
    values: list = dataclasses.field(default_factory=list)  # [(key, str value)]


class ThrottledLog:
    """Log the first occurrence of each key at once, then at most once per `period` with a count."""

    def __init__(self, log: Callable[[str], None] | None, period: float = 5.0, clock=time.monotonic):
        self._log = log
        self._period = period
        self._clock = clock
        self._last: dict[str, float] = {}
        self._suppressed: collections.Counter = collections.Counter()

    def __call__(self, key: str, text: str) -> None:
        if self._log is None:
            return
        now = self._clock()
        last = self._last.get(key)
        if last is not None and 0 <= now - last < self._period:  # (a clock that went back: log now)
            self._suppressed[key] += 1
            return
        n = self._suppressed.pop(key, 0)
        self._last[key] = now
        self._log(text + (f" (+{n} similar in the last {now - last:.1f} s)" if n else ""))


@dataclasses.dataclass
class FrameStats:
    count: int = 0
    last_rx: float | None = None  # monotonic receive time of the last valid frame
    last_counter: int | None = None
    lost: int = 0  # frames missing according to the sequence counter
    repeated: int = 0  # same counter twice in a row (frozen sender)
    repeat_run: int = 0  # consecutive repeats of the current counter value
    errors: int = 0  # frames of this ID rejected by the codec


class HealthMonitor:
    """Counters and staleness of the received bus traffic (thread-safe: rx thread vs diag timer)."""

    def __init__(self, protocol: Protocol, stale_timeout: float = 0.05, clock=time.monotonic,
                 log: Callable[[str], None] | None = None, rate_window: float = 1.0, unknown_ids_top: int = 16):
        if stale_timeout <= 0:
            raise ValueError(f"stale_timeout must be > 0 s, got {stale_timeout}")
        self.protocol = protocol
        self.stale_timeout = stale_timeout
        self.clock = clock
        self.log = ThrottledLog(log, clock=clock)
        self._lock = threading.Lock()
        self.started = clock()
        self.frames = {s.name: FrameStats() for s in protocol.received_frames()}
        self.expected = tuple(s.name for s in protocol.received_frames() if s.send_type == "Cyclic")
        self.stale_limit = {s.name: max(stale_timeout, STALE_CYCLES * (s.cycle_time_s or 0.0))
                            for s in protocol.received_frames()}
        self.errors: collections.Counter = collections.Counter()  # kind -> count
        # "0x7FF" / "0x00000110x" (extended) -> count; bounded (top N + "others")
        self.unknown_ids = TopCounter(unknown_ids_top)
        self.error_frames = 0
        self.remote_frames = 0
        self.foreign_commands = 0  # frames of the HLC's own IDs seen on the bus (second controller?)
        self.bus_state = "active"
        self.last_error_text = ""
        self._rate_window = rate_window
        self._rate_t0 = self.started
        self._rate_counts0 = {n: 0 for n in self.frames}
        self.rates = {n: 0.0 for n in self.frames}

    # ---------------------------------------------------------------- events (rx thread)
    def on_frame(self, name: str, counter: int | None, now: float) -> None:
        st = self.frames.get(name)
        if st is None:  # one of our own command frames seen on the bus
            self.foreign_commands += 1
            self.log("foreign", f"frame {name} is sent by the HLC but was received: a second controller on the bus?")
            return
        st.count += 1
        st.last_rx = now
        if counter is not None:
            if st.last_counter is not None:
                gap = (counter - st.last_counter) % COUNTER_MODULO
                if gap == 0:
                    st.repeated += 1
                    st.repeat_run += 1
                else:
                    st.repeat_run = 0
                    if gap > 1:
                        st.lost += gap - 1
            st.last_counter = counter
        if self.bus_state == "bus_off":  # traffic flows again: the controller recovered
            self.bus_state = "active"

    def on_reject(self, kind: str, frame_id: int, text: str, is_extended_id: bool = False) -> None:
        with self._lock:
            self.errors[kind] += 1
            if kind == "unknown_id":
                self.unknown_ids.add(f"0x{frame_id:08X}x" if is_extended_id else f"0x{frame_id:03X}")
            else:
                spec = self.protocol.spec_by_id(frame_id)
                if spec is not None and spec.name in self.frames:
                    self.frames[spec.name].errors += 1
            self.last_error_text = text
        self.log(kind, f"dropped CAN frame: {text}")

    def on_error_frame(self, arbitration_id: int, data: bytes) -> None:
        self.error_frames += 1
        new_state = bus_state_from_error_frame(arbitration_id, bytes(data), self.bus_state)
        if new_state != self.bus_state:
            self.log("bus_state", f"CAN bus state {self.bus_state} -> {new_state} (error frame 0x{arbitration_id:X})")
        self.bus_state = new_state
        self.log("error_frame", f"CAN error frame class 0x{arbitration_id & 0x1FFFFFFF:X} data {bytes(data).hex()}")

    def on_remote_frame(self, frame_id: int) -> None:
        self.remote_frames += 1
        self.log("remote", f"ignored remote frame 0x{frame_id:X}")

    def reset_counters_after_reopen(self) -> None:
        """Sequence counters restart meaningfully after a reopen: do not count the gap as losses."""
        for st in self.frames.values():
            st.last_counter = None
            st.repeat_run = 0

    # ---------------------------------------------------------------- queries
    def stale_frames(self, now: float | None = None) -> list[str]:
        """Expected frames without a valid frame for more than stale_timeout (never-seen ones too,
        once the bridge has run longer than stale_timeout)."""
        now = self.clock() if now is None else now
        out = []
        for name in self.expected:
            last = self.frames[name].last_rx
            ref = self.started if last is None else last
            if now - ref > self.stale_limit[name]:
                out.append(name)
        return out

    def _update_rates(self, now: float) -> None:
        dt = now - self._rate_t0
        if dt < self._rate_window:
            return
        for name, st in self.frames.items():
            self.rates[name] = (st.count - self._rate_counts0[name]) / dt
            self._rate_counts0[name] = st.count
        self._rate_t0 = now

    def diagnostics(self, now: float | None = None, bus_info: dict | None = None,
                    prefix: str = "hexo_can_bridge") -> list[DiagStatus]:
        """Bus status + one status per received frame (rate vs nominal, stale, errors)."""
        now = self.clock() if now is None else now
        bus_info = dict(bus_info or {})
        with self._lock:
            self._update_rates(now)
            stale = set(self.stale_frames(now))
            errors = dict(self.errors)
            unknown = self.unknown_ids.text()
            last_error = self.last_error_text
        connected = bus_info.get("connected", True)
        drops = int(bus_info.get("kernel_drops", 0))
        level = OK
        problems = []
        if not connected:
            level = ERROR
            problems.append("interface not open (reopening)")
        if self.bus_state == "bus_off":
            level = ERROR
            problems.append("bus-off")
        elif self.bus_state in ("passive", "warning"):
            level = max(level, WARN)
            problems.append(f"error {self.bus_state}")
        if stale:
            level = max(level, ERROR)
            problems.append(f"{len(stale)} frame(s) stale > {self.stale_timeout * 1000:.0f} ms")
        if sum(errors.values()):
            level = max(level, WARN)
            problems.append(f"{sum(errors.values())} frame(s) rejected")
        if self.error_frames:
            level = max(level, WARN)
            problems.append(f"{self.error_frames} error frame(s)")
        if drops:
            level = max(level, WARN)
            problems.append(f"{drops} frame(s) dropped by the kernel")
        if self.foreign_commands:
            level = max(level, WARN)
            problems.append("HLC frames from another sender")
        bus = DiagStatus(level=level, name=f"{prefix}: bus", hardware_id=str(bus_info.get("channel", "")),
                         message="; ".join(problems) if problems else "OK")
        bus.values = [
            ("interface", str(bus_info.get("interface", ""))),
            ("channel", str(bus_info.get("channel", ""))),
            ("connected", str(connected)),
            ("bus_state", self.bus_state),
            ("reopen_count", str(bus_info.get("reopen_count", 0))),
            ("open_failures", str(bus_info.get("open_failures", 0))),
            ("kernel_drops", str(drops)),
            ("send_failures", str(bus_info.get("send_failures", 0))),
            ("error_frames", str(self.error_frames)),
            ("remote_frames", str(self.remote_frames)),
            ("foreign_command_frames", str(self.foreign_commands)),
            ("unknown_ids", unknown),
            ("stale_frames", ", ".join(sorted(stale)) or "none"),
            ("last_error", last_error or "none"),
        ] + [(f"rejected_{k}", str(v)) for k, v in sorted(errors.items())]
        out = [bus]
        for name, st in self.frames.items():
            spec = self.protocol.spec(name)
            nominal = 1.0 / spec.cycle_time_s if spec.cycle_time_s else 0.0
            if name in stale:
                lvl, text = STALE, "stale" if st.last_rx is not None else "never received"
            elif st.errors or st.lost:
                lvl, text = WARN, "frames rejected or lost"
            else:
                lvl, text = OK, "OK"
            age = "never" if st.last_rx is None else f"{(now - st.last_rx) * 1000:.1f}"
            out.append(DiagStatus(level=lvl, name=f"{prefix}: frame {name}", message=text,
                                  hardware_id=f"0x{spec.frame_id:03X}", values=[
                                      ("rate_hz", f"{self.rates[name]:.1f}"),
                                      ("nominal_hz", f"{nominal:g}" if spec.send_type == "Cyclic" else "event"),
                                      ("age_ms", age),
                                      ("received", str(st.count)),
                                      ("rejected", str(st.errors)),
                                      ("lost_by_counter", str(st.lost)),
                                      ("repeated_counter", str(st.repeated)),
                                  ]))
        return out
