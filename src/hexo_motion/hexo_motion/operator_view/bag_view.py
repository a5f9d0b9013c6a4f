"""`hexo-view BAG`: the operator page on a recorded bag, with a time slider and play/pause.

    hexo-view BAG [--model MODEL.json] [--host 127.0.0.1] [--port 0] [--allow-remote] [--rate 25]
                  [--topic KIND=NAME ...] [--open]

BAG is a rosbag2 folder or one .mcap (read with hexo_motion.bag.BagReader). The view's topics are
those of operator_view.core.TOPICS (change one with --topic reference=/other/reference); a kind
whose topic the bag lacks is found by its message type when exactly one topic has it. The page
shows the same state as the live view at the slider's time (the bag's receive time): the state at
any instant is computed by replaying the bag into a fresh ViewCore from the nearest checkpoint
(one every `CHECKPOINT` s of bag time), so jumping back or forth costs at most that much replay.
Prints the page's URL and serves until Ctrl-C. Exit 2 on a usage error or an unreadable bag.
"""
from __future__ import annotations

import argparse
import bisect
import copy
import math
import sys
import threading
import time

from .core import TOPICS, ViewCore
from .server import ViewServer, check_bind

CHECKPOINT = 2.0          # s of bag time between core checkpoints
RATES = (0.25, 0.5, 1.0, 2.0, 4.0, 8.0)
OUTLIER = 86400.0         # s from the median log time beyond which a message is on another clock


class BagSession:
    """The bag's messages in memory (receive time order) and a playback position.

    ``seek(t)`` / ``advance(dt)`` move the position (bag seconds since its first message);
    ``snapshot()`` is the page's state there. Thread-safe (one lock)."""

    def __init__(self, events, model=None, path: str = "", topics: dict | None = None, skipped=None):
        self.events = sorted(events, key=lambda e: e[0])      # (t_abs_s, kind, msg)
        self.model, self.path, self.topics = model, path, dict(topics or {})
        self.skipped = dict(skipped or {})
        self.times = [e[0] for e in self.events]
        self.start = self.times[0] if self.times else 0.0
        self.end = self.times[-1] if self.times else 0.0
        self.lock = threading.Lock()
        self.playing, self.rate = False, 1.0
        self._checkpoints: list[tuple[float, int, ViewCore]] = []
        self._build_checkpoints()
        self._core, self._index, self.position = self._fresh(), 0, 0.0
        self._last_tick = None

    def _fresh(self) -> ViewCore:
        core = ViewCore(model=self.model)
        core.reset_available = (False, "bag view: no operator reset on a recording")
        return core

    def _build_checkpoints(self) -> None:
        core, i, next_cp = self._fresh(), 0, self.start
        while True:
            # state with every message at time < next_cp fed
            while i < len(self.events) and self.events[i][0] < next_cp:
                t, kind, msg = self.events[i]
                core.feed(kind, msg, t)
                i += 1
            self._checkpoints.append((next_cp, i, self._copy(core)))
            if i >= len(self.events):
                break
            # Across a gap in the bag the state does not change until its next message: no
            # checkpoint per 2 s of nothing (a stray stamp far from the rest would make millions).
            next_cp = max(next_cp + CHECKPOINT, self.events[i][0])

    def _copy(self, core: ViewCore) -> ViewCore:
        # the model is immutable: share it instead of copying it into every checkpoint
        return copy.deepcopy(core, {id(self.model): self.model} if self.model is not None else None)

    @property
    def duration(self) -> float:
        return self.end - self.start

    def _feed_until(self, t_abs: float) -> None:
        ev = self.events
        i, core = self._index, self._core
        while i < len(ev) and ev[i][0] <= t_abs:
            core.feed(ev[i][1], ev[i][2], ev[i][0])
            i += 1
        self._index = i

    def seek(self, position: float) -> None:
        with self.lock:
            self._seek(position)

    def _seek(self, position: float) -> None:
        if not math.isfinite(position):
            return
        position = min(max(0.0, float(position)), self.duration)
        t_abs = self.start + position
        if position < self.position or t_abs - (self.start + self.position) > CHECKPOINT:
            k = bisect.bisect_right([c[0] for c in self._checkpoints], t_abs) - 1
            _, idx, core = self._checkpoints[max(k, 0)]
            self._core, self._index = self._copy(core), idx
        self._feed_until(t_abs)
        self.position = position

    def tick(self, now: float | None = None) -> None:
        """Advance while playing by the wall time since the last tick times the rate."""
        now = time.monotonic() if now is None else now
        with self.lock:
            last, self._last_tick = self._last_tick, now
            if not self.playing or last is None:
                return
            self._seek(self.position + (now - last) * self.rate)
            if self.position >= self.duration:
                self.playing = False

    def command(self, cmd: dict) -> None:
        """A control from the page: {"cmd": "seek", "t": s} | play | pause | {"cmd": "rate", "value": x}."""
        what = cmd.get("cmd")
        with self.lock:
            if what == "seek":
                try:
                    self._seek(float(cmd.get("t")))
                except (TypeError, ValueError):
                    return
            elif what == "play":
                if self.position >= self.duration:
                    self._seek(0.0)
                self.playing, self._last_tick = True, time.monotonic()
            elif what == "pause":
                self.playing = False
            elif what == "rate":
                try:
                    value = float(cmd.get("value"))
                except (TypeError, ValueError):
                    return
                if value in RATES:
                    self.rate = value

    def snapshot(self) -> dict:
        self.tick()
        with self.lock:
            snap = self._core.snapshot(self.start + self.position)
            snap["kind"] = "bag"
            snap["bag"] = {"path": self.path, "position": round(self.position, 3), "duration": round(self.duration, 3),
                           "start": round(self.start, 3), "playing": self.playing, "rate": self.rate,
                           "rates": list(RATES), "messages": len(self.events), "topics": self.topics,
                           "skipped": self.skipped}
        return snap


def load_bag(path: str, overrides: dict | None = None):
    """(events, topics used per kind, skipped topics) of a bag, through hexo_motion.bag.BagReader."""
    from ..bag import BagReader
    reader = BagReader(path)
    info = reader.topics()
    chosen, skipped = {}, {}
    for kind, (default, type_name) in TOPICS.items():
        name = (overrides or {}).get(kind, default)
        if name in info and info[name].type_name == type_name:
            chosen[name] = kind
            continue
        same = [n for n, ti in info.items() if ti.type_name == type_name]
        if len(same) == 1 and not (overrides and kind in overrides):
            chosen[same[0]] = kind
        elif len(same) > 1:
            skipped[kind] = f"{name} not in the bag; {len(same)} topics of {type_name}: pass --topic {kind}=NAME"
    events = []
    for m, msg in reader.typed_messages(list(chosen)):
        if msg is not None:
            events.append((m.log_time * 1e-9, chosen[m.topic], msg))
    # A recorder on simulated time stamps what it got before the first /clock with another clock
    # (0 or wall time): messages more than a day away from the bag's median time are left out.
    if events:
        times = sorted(e[0] for e in events)
        median = times[len(times) // 2]
        kept = [e for e in events if abs(e[0] - median) <= OUTLIER]
        if len(kept) < len(events):
            skipped["other_clock"] = (f"{len(events) - len(kept)} messages stamped more than {OUTLIER:.0f} s from the "
                                      f"bag's median time (recorded before the simulated clock started?) left out")
        events = kept
    return events, {kind: name for name, kind in chosen.items()}, skipped


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="hexo-view", description=__doc__.splitlines()[0])
    ap.add_argument("bag", help="rosbag2 folder or .mcap file")
    ap.add_argument("--model", default="", help="ProMP model file (hexo-learn) for the +-2 sigma band")
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, default=0, help="TCP port (default 0: a free one, printed)")
    ap.add_argument("--allow-remote", action="store_true", help="allow a non-loopback --host")
    ap.add_argument("--rate", type=float, default=25.0, help="snapshots per second to the page (>= 20)")
    ap.add_argument("--topic", action="append", default=[], metavar="KIND=NAME",
                    help=f"topic of a kind ({', '.join(TOPICS)})")
    ap.add_argument("--open", action="store_true", help="open the page in the default browser")
    args = ap.parse_args(sys.argv[1:] if argv is None else argv)
    overrides = {}
    for item in args.topic:
        kind, sep, name = item.partition("=")
        if not sep or kind not in TOPICS or not name:
            print(f"hexo-view: error: --topic {item!r}: expected KIND=NAME with KIND in {list(TOPICS)}", file=sys.stderr)
            return 2
        overrides[kind] = name
    model = None
    try:
        check_bind(args.host, args.allow_remote)        # before reading a possibly large bag
        if args.model:
            from ..core import promp_io
            model = promp_io.load(args.model)
        from ..bag import BagReadError
        try:
            events, topics, skipped = load_bag(args.bag, overrides)
        except BagReadError as exc:
            print(f"hexo-view: error: {exc}", file=sys.stderr)
            return 2
        if not events:
            print(f"hexo-view: error: {args.bag} has none of the view's topics ({[t for t, _ in TOPICS.values()]})",
                  file=sys.stderr)
            return 2
        session = BagSession(events, model=model, path=str(args.bag), topics=topics, skipped=skipped)
        server = ViewServer(session.snapshot, kind="bag", host=args.host, port=args.port, rate=args.rate,
                            allow_remote=args.allow_remote, command=session.command, title=str(args.bag)).start()
    except (ValueError, OSError, FileNotFoundError) as exc:
        print(f"hexo-view: error: {exc}", file=sys.stderr)
        return 2
    print(f"hexo-view: {args.bag}: {len(events)} messages, {session.duration:.1f} s, topics {topics}", flush=True)
    for kind, why in skipped.items():
        print(f"hexo-view: {kind}: {why}", flush=True)
    print(f"hexo-view: serving {server.url} (Ctrl-C to stop)", flush=True)
    if args.open:
        import webbrowser
        webbrowser.open(server.url)
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
