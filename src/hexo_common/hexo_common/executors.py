"""The executor every HEXO process spins its nodes with, chosen once.

    executor = make_executor()                  # $HEXO_EXECUTOR, else "events"
    executor = make_executor("single", context=ctx)

Kinds (`EXECUTOR_KINDS`):
* ``events``: rclpy's EventsExecutor (`rclpy.experimental`, C++; callbacks run in the spinning
  thread, in arrival order). The default: on this 2-core machine it costs a third of the CPU per
  received message of the SingleThreadedExecutor (docs/decisions.md, "Executors").
* ``single``: rclpy.executors.SingleThreadedExecutor (rebuilds a wait set in Python per wake-up).
* ``multi``: rclpy.executors.MultiThreadedExecutor with `threads` workers (callbacks of different
  MutuallyExclusive groups may run at the same time; they still share the GIL).

`make_executor(kind=None, context=None, threads=2)` raises ValueError naming the kind when it is
not one of these (also when $HEXO_EXECUTOR holds a wrong one). Imports rclpy.
"""
from __future__ import annotations

import os

EXECUTOR_ENV = "HEXO_EXECUTOR"
EXECUTOR_KINDS = ("events", "single", "multi")
DEFAULT_EXECUTOR = "events"


def executor_kind(kind: str | None = None) -> str:
    """`kind`, else $HEXO_EXECUTOR, else DEFAULT_EXECUTOR; ValueError if not in EXECUTOR_KINDS."""
    chosen = kind if kind is not None else os.environ.get(EXECUTOR_ENV, "") or DEFAULT_EXECUTOR
    if chosen not in EXECUTOR_KINDS:
        source = "" if kind is not None else f" (from ${EXECUTOR_ENV})"
        raise ValueError(f"unknown executor {chosen!r}{source}: choose one of {', '.join(EXECUTOR_KINDS)}")
    return chosen


def make_executor(kind: str | None = None, context=None, threads: int = 2):
    """A new executor of `kind` (see the module doc) on `context` (None: rclpy's default)."""
    import rclpy.executors

    chosen = executor_kind(kind)
    if chosen == "events":
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    if chosen == "multi":
        if threads < 1:
            raise ValueError(f"a MultiThreadedExecutor needs threads >= 1, got {threads}")
        return rclpy.executors.MultiThreadedExecutor(num_threads=threads, context=context)
    return rclpy.executors.SingleThreadedExecutor(context=context)
