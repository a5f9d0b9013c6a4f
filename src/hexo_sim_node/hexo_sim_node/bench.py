"""Printed figures (not a test): how much faster than real time SimCore runs on this machine.

    python -m hexo_sim_node.bench [--seconds 5] [--subject train_1]

Reports, without a bus and on python-can's in-process virtual bus with one receiver, the
simulated seconds per wall second and the frames per wall second (the bus budget is ~5,630
frames per simulated second).
"""
from __future__ import annotations

import argparse
import time


def main(argv=None) -> int:
    import can

    from .sim_core import SimCore

    ap = argparse.ArgumentParser(prog="hexo_sim_node.bench", description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--subject", default="train_1")
    args = ap.parse_args(argv)
    for label, with_bus in (("no bus", False), ("virtual bus + 1 receiver", True)):
        tx = rx = None
        if with_bus:
            tx, rx = can.Bus(interface="virtual", channel="hexo-bench"), can.Bus(interface="virtual", channel="hexo-bench")
        sim = SimCore(args.subject, seed=0, bus=tx)
        t0 = time.perf_counter()
        sim.run_for(args.seconds)
        wall = time.perf_counter() - t0
        frames = sum(sim.frame_counts.values())
        print(f"{label:26s}: {args.seconds:.1f} s simulated in {wall:.2f} s = {args.seconds / wall:5.1f} x real time, "
              f"{frames / wall:8.0f} frames/s, {wall / (args.seconds / sim.dt) * 1e6:6.1f} us/tick")
        if with_bus:
            tx.shutdown()
            rx.shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
