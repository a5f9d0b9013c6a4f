"""The command path: validate references, send command frames, and the safe-stop watchdog.

States:
  WAITING    no reference has arrived yet: nothing is sent (the ARM stays in its own start mode).
  ACTIVE     the latest valid reference is younger than `timeout`: every `tick` (the DBC cycle of
             the command frames) sends one command frame per joint from it (zero-order hold when
             the generator is slower than the bus cycle).
  SAFE_STOP  no valid reference for `timeout` (references stopped, or only invalid ones arrive):
             no command frames; the safe-stop frame is sent every safe-stop cycle (DBC) with
             reason REFERENCE_TIMEOUT or INVALID_REFERENCE.
Once any reference (valid or not) has arrived the watchdog is armed. With `latch=False` (default)
a fresh valid reference returns to ACTIVE: the ARM itself stays in SAFE_STOP until its operator
procedure re-enables the drives, so resuming the stream cannot move a joint on its own. With
`latch=True` only `reset()` leaves SAFE_STOP.

A reference is invalid (counted per reason, never encoded) when: joint names are not exactly the
mapping's joints (each once), array lengths differ, a value is NaN/inf, a value lies outside the
DBC's [min|max] of the command signal (the joint limits), or the status is not a value of the
DBC's mode table.
"""
from __future__ import annotations

import collections
import math
import threading
import time
from typing import Callable, Sequence

from .protocol import EncodeError, Protocol

WAITING, ACTIVE, SAFE_STOP = "WAITING", "ACTIVE", "SAFE_STOP"


class InvalidReference(ValueError):
    def __init__(self, reason: str, text: str):
        super().__init__(text)
        self.reason = reason


class CommandWatchdog:
    """Reference -> command frames, with the safe-stop watchdog. Thread-safe (ROS callback vs tx loop)."""

    def __init__(self, protocol: Protocol, send: Callable[[int, bytes], bool], timeout: float = 0.1,
                 clock=time.monotonic, latch: bool = False, log: Callable[[str, str], None] | None = None):
        if timeout <= 0:
            raise ValueError(f"watchdog timeout must be > 0 s, got {timeout}")
        self.p = protocol
        self.send = send
        self.timeout = timeout
        self.clock = clock
        self.latch = latch
        self.log = log or (lambda key, text: None)
        self._lock = threading.Lock()
        m = protocol.mapping
        self.joint_names = m.joint_names
        cmds = [j.command for j in m.joints]
        self._limits = [(protocol.signal_range(c.frame, c.signal("position")),
                         protocol.signal_range(c.frame, c.signal("velocity"))) for c in cmds]
        mode_sig = protocol.spec(cmds[0].frame).message.get_signal_by_name(cmds[0].signal("mode"))
        self._modes = set(int(k) for k in (mode_sig.choices or {}))
        ss = m.safe_stop
        self.safe_stop_period = protocol.cycle_time(ss.frame) or 0.02
        self.command_period = min(protocol.cycle_time(c.frame) or 0.005 for c in cmds)
        self.state = WAITING
        self.safe_stop_reason = ""
        self._ref = None  # (positions, velocities, mode) in mapping joint order
        self._last_valid = None
        self._last_invalid = None
        self._armed = False
        self._last_ss_sent = -math.inf
        self.valid_count = 0
        self.invalid: collections.Counter = collections.Counter()
        self.commands_sent = 0
        self.safe_stops_sent = 0
        self.send_failures = 0
        self.safe_stop_events = 0

    # ---------------------------------------------------------------- input (ROS callback)
    def validate(self, joint_names: Sequence[str], position: Sequence[float], velocity: Sequence[float],
                 status: int) -> tuple[list[float], list[float], int]:
        """Reorder to the mapping's joint order and check everything; raise InvalidReference."""
        names = list(joint_names)
        if len(set(names)) != len(names) or set(names) != set(self.joint_names):
            raise InvalidReference("joint_names", f"joint_names {names} must be exactly {list(self.joint_names)}")
        if len(position) != len(names) or len(velocity) != len(names):
            raise InvalidReference("length", f"{len(names)} joint names but {len(position)} positions and "
                                             f"{len(velocity)} velocities")
        if int(status) not in self._modes:
            raise InvalidReference("status", f"status {status} is not one of {sorted(self._modes)}")
        idx = {n: i for i, n in enumerate(names)}
        pos, vel = [], []
        for j, name in enumerate(self.joint_names):
            p, v = float(position[idx[name]]), float(velocity[idx[name]])
            if not (math.isfinite(p) and math.isfinite(v)):
                raise InvalidReference("not_finite", f"{name}: position {p}, velocity {v} not finite")
            (plo, phi), (vlo, vhi) = self._limits[j]
            if not plo <= p <= phi:
                raise InvalidReference("out_of_range", f"{name}: position {p} rad outside [{plo}, {phi}]")
            if not vlo <= v <= vhi:
                raise InvalidReference("out_of_range", f"{name}: velocity {v} rad/s outside [{vlo}, {vhi}]")
            pos.append(p)
            vel.append(v)
        return pos, vel, int(status)

    def on_reference(self, joint_names, position, velocity, status, now: float | None = None) -> bool:
        """Accept or reject one reference. Returns True when it was valid."""
        now = self.clock() if now is None else now
        try:
            ref = self.validate(joint_names, position, velocity, status)
        except InvalidReference as exc:
            with self._lock:
                self.invalid[exc.reason] += 1
                self._last_invalid = now
                self._armed = True
            self.log("invalid_reference", f"rejected reference ({exc.reason}): {exc}")
            return False
        with self._lock:
            self._ref = ref
            self._last_valid = now
            self._armed = True
            self.valid_count += 1
        return True

    # ---------------------------------------------------------------- output (tx loop)
    def tick(self, now: float | None = None) -> str:
        """Send what the current state requires; return the state."""
        now = self.clock() if now is None else now
        with self._lock:
            fresh = self._last_valid is not None and now - self._last_valid <= self.timeout
            if not self._armed:
                self.state = WAITING
                return self.state
            if fresh and not (self.latch and self.state == SAFE_STOP):
                self.state = ACTIVE
                self.safe_stop_reason = ""
                ref = self._ref
            else:
                if self.state != SAFE_STOP:
                    self.safe_stop_events += 1
                    recent_invalid = self._last_invalid is not None and now - self._last_invalid <= self.timeout
                    self.safe_stop_reason = "INVALID_REFERENCE" if recent_invalid else "REFERENCE_TIMEOUT"
                    self.log("safe_stop", f"safe stop: {self.safe_stop_reason} (no valid reference for "
                                          f"{self.timeout * 1000:.0f} ms)")
                    self._last_ss_sent = -math.inf
                self.state = SAFE_STOP
                ref = None
        if ref is not None:
            pos, vel, mode = ref
            for name, p, v in zip(self.joint_names, pos, vel):
                try:
                    frame_id, data = self.p.encode_command(name, p, v, mode)
                except EncodeError as exc:  # cannot happen after validate; never send a guess
                    self.invalid["encode"] += 1
                    self.log("encode", f"command not encoded: {exc}")
                    continue
                self._send(frame_id, data, "commands_sent")
        elif now - self._last_ss_sent >= self.safe_stop_period * 0.999:
            self._last_ss_sent = now
            self._send(*self.p.encode_safe_stop(self.safe_stop_reason), "safe_stops_sent")
        return self.state

    def _send(self, frame_id: int, data: bytes, counter: str) -> None:
        if self.send(frame_id, data):
            setattr(self, counter, getattr(self, counter) + 1)
        else:
            self.send_failures += 1

    def shutdown(self) -> None:
        """Bridge going down: command the safe stop once (if references were ever being sent)."""
        if self._armed:
            self._send(*self.p.encode_safe_stop("BRIDGE_SHUTDOWN"), "safe_stops_sent")

    def reset(self) -> None:
        """Leave a latched SAFE_STOP (operator action); the next valid reference resumes commands."""
        with self._lock:
            if self.state == SAFE_STOP:
                self.state = WAITING if self._ref is None else ACTIVE
            self._armed = self._ref is not None

    def summary(self) -> dict:
        return {"state": self.state, "safe_stop_reason": self.safe_stop_reason or "none",
                "valid_references": self.valid_count,
                "invalid_references": sum(self.invalid.values()),
                **{f"invalid_{k}": v for k, v in sorted(self.invalid.items())},
                "commands_sent": self.commands_sent, "safe_stops_sent": self.safe_stops_sent,
                "safe_stop_events": self.safe_stop_events, "send_failures": self.send_failures,
                "timeout_ms": round(self.timeout * 1000.0, 1)}
