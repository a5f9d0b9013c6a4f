"""A userspace network link between two network namespaces: delay, random loss, cut.

Used by the two-computer test when the kernel has no `netem` qdisc (this machine's kernel is built
without CONFIG_NET_SCH_NETEM, so `tc qdisc add ... netem` answers "Specified qdisc kind is
unknown"). Each namespace has a TUN device (an IP interface whose packets a process reads and
writes); this process holds both, reads every IP packet one side sends and writes it into the
other side after `delay` ms, unless it drops it (probability `loss`, seeded) or the link is cut.
Multicast packets are dropped and counted: discovery must work by unicast peers alone.

    python link_relay.py --ns-a EXO --ns-b BASE --dev hexo0 --seed 1
    stdin commands: "delay MS", "loss P", "cut", "restore", "stats" (prints one JSON line), "quit"

Delay and loss apply to both directions (20 ms = 20 ms one way, 40 ms round trip). Packets of
one direction leave in their arrival order. Needs root (setns into the namespaces).
"""
from __future__ import annotations

import argparse
import collections
import ctypes
import fcntl
import heapq
import json
import os
import random
import select
import struct
import sys
import time

CLONE_NEWNET = 0x40000000
TUNSETIFF = 0x400454CA
IFF_TUN, IFF_NO_PI = 0x0001, 0x1000
_libc = ctypes.CDLL("libc.so.6", use_errno=True)


def _setns(path: str) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        if _libc.setns(fd, CLONE_NEWNET) != 0:
            err = ctypes.get_errno()
            raise OSError(err, f"setns({path}): {os.strerror(err)}")
    finally:
        os.close(fd)


def open_tun(namespace: str, dev: str) -> int:
    """Attach to the (persistent) TUN device `dev` of `namespace`; the fd stays bound to it."""
    home = os.open("/proc/self/ns/net", os.O_RDONLY)
    try:
        _setns(f"/var/run/netns/{namespace}")
        fd = os.open("/dev/net/tun", os.O_RDWR | os.O_NONBLOCK)
        fcntl.ioctl(fd, TUNSETIFF, struct.pack("16sH", dev.encode(), IFF_TUN | IFF_NO_PI))
        return fd
    finally:
        if _libc.setns(home, CLONE_NEWNET) != 0:
            raise OSError(ctypes.get_errno(), "cannot return to the original network namespace")
        os.close(home)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ns-a", required=True)
    ap.add_argument("--ns-b", required=True)
    ap.add_argument("--dev", default="hexo0")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    fds = {"a": open_tun(args.ns_a, args.dev), "b": open_tun(args.ns_b, args.dev)}
    other = {fds["a"]: ("a->b", fds["b"]), fds["b"]: ("b->a", fds["a"])}
    rng = random.Random(args.seed)
    delay, loss, cut = 0.0, 0.0, False
    stats = collections.Counter()
    pending: list = []      # heap of (release time, seq, out fd, packet, direction)
    seq = 0
    stdin = sys.stdin.fileno()
    print(json.dumps({"ready": True}), flush=True)
    while True:
        now = time.monotonic()
        while pending and pending[0][0] <= now:
            _, _, out, packet, direction = heapq.heappop(pending)
            try:
                os.write(out, packet)
                stats[f"{direction}.forwarded"] += 1
            except OSError:       # the receiving interface is down: the packet is lost
                stats[f"{direction}.undeliverable"] += 1
        timeout = max(0.0, pending[0][0] - now) if pending else 0.5
        ready, _, _ = select.select([fds["a"], fds["b"], stdin], [], [], timeout)
        for fd in ready:
            if fd == stdin:
                line = sys.stdin.readline()
                if not line:
                    return 0
                words = line.split()
                if not words:
                    continue
                if words[0] == "delay":
                    delay = float(words[1]) / 1000.0
                elif words[0] == "loss":
                    loss = float(words[1])
                elif words[0] == "cut":
                    cut = True
                elif words[0] == "restore":
                    cut = False
                elif words[0] == "quit":
                    return 0
                reply = {"delay_ms": delay * 1000.0, "loss": loss, "cut": cut, **stats} if words[0] == "stats" \
                    else {"ok": words[0]}
                print(json.dumps(reply), flush=True)
                continue
            direction, out = other[fd]
            for _ in range(256):          # drain what is queued, then look at the timers again
                try:
                    packet = os.read(fd, 65536)
                except BlockingIOError:
                    break
                except OSError:
                    break
                stats[f"{direction}.read"] += 1
                if len(packet) >= 20 and packet[0] >> 4 == 4 and 224 <= packet[16] <= 239:
                    stats[f"{direction}.multicast_dropped"] += 1
                    continue
                if cut:
                    stats[f"{direction}.cut"] += 1
                    continue
                if loss > 0.0 and rng.random() < loss:
                    stats[f"{direction}.lost"] += 1
                    continue
                seq += 1
                heapq.heappush(pending, (time.monotonic() + delay, seq, out, packet, direction))


if __name__ == "__main__":
    sys.exit(main())
