"""The one `main` of every HEXO node: init, build the node, spin until SIGINT/SIGTERM, close.

    def main(args=None):
        raise SystemExit(run_node(GaitPhaseNode, args, name="gait_phase"))

Contract of `run_node`:
* `rclpy.init(args=args)`; then `factory()` builds the node. A startup error (ValueError, which
  includes the parameter, joint-limit, mapping and signing-key errors, and OSError: a file or bus
  that cannot be opened) prints `[<name>] error: <message>` to stderr and returns 2.
* Spins (a SingleThreadedExecutor) until Ctrl-C, SIGTERM (turned into a clean rclpy shutdown so
  persisted state and files are finalised), the context shutting down, or `until(node)` turning
  true (checked every `poll` s; e.g. a simulator that ran its duration).
* Always calls the node's `close()` (if it has one), destroys the node and shuts rclpy down.
* Returns `exit_code(node)` (default 0).
"""
from __future__ import annotations

import signal
import sys
from typing import Callable, Optional, Sequence

STARTUP_ERRORS = (ValueError, OSError, KeyError)


def run_node(factory: Callable[[], object], args: Optional[Sequence[str]] = None, *, name: str,
             until: Optional[Callable[[object], bool]] = None, poll: float = 0.1,
             exit_code: Optional[Callable[[object], int]] = None) -> int:
    """Run one node to the end (see the module doc). `name` prefixes the startup error message;
    `poll` (s, > 0) is the spin timeout while `until` is watched. Returns the process exit code."""
    import rclpy
    import rclpy.executors

    rclpy.init(args=args)
    node = None
    try:
        try:
            node = factory()
        except STARTUP_ERRORS as err:
            print(f"[{name}] error: {err}", file=sys.stderr, flush=True)
            return 2
        previous = signal.signal(signal.SIGTERM, lambda *_: rclpy.try_shutdown())
        executor = rclpy.executors.SingleThreadedExecutor()
        executor.add_node(node)
        try:
            while rclpy.ok() and not (until is not None and until(node)):
                executor.spin_once(timeout_sec=poll if until is not None else None)
        except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
            pass
        except RuntimeError:
            if rclpy.ok():
                raise           # (a take interrupted by the shutdown signal is not an error)
        finally:
            signal.signal(signal.SIGTERM, previous)
        return int(exit_code(node)) if exit_code is not None else 0
    finally:
        if node is not None:
            close = getattr(node, "close", None)
            if close is not None:
                close()
            node.destroy_node()
        rclpy.try_shutdown()
