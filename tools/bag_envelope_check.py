#!/usr/bin/env python3
"""Independent check of the commanded motion in MCAP bags against the joint limits.

Reads the bags with the `mcap` / `mcap-ros2-support` packages (not hexo_motion.bag), the limits
straight from the parameter file's `/**: ros__parameters: joint_limits` section, by joint name,
and checks every consecutive pair of /hexo/reference and /hexo/command_sent messages:

    |q_k - q_(k-1)| <= velocity_max * (t_k - t_(k-1)) + 1e-9     (t = header stamps, exact ns)
    position_min <= q_k <= position_max

A velocity violation is counted per joint and pair; the worst implied rate is printed next to the
limit. Exit code 1 when any violation was found, 2 on bad input (no such bag, no limits).

    tools/bag_envelope_check.py results/demo/bags/*/          # folders or .mcap files
    tools/bag_envelope_check.py --params config/hexo_motion.yaml BAG...
"""
from __future__ import annotations

import argparse
import math
import pathlib
import sys

import yaml

TOPICS = ("/hexo/reference", "/hexo/command_sent")
TOL = 1e-9


def load_limits(path: pathlib.Path) -> dict[str, dict[str, float]]:
    doc = yaml.safe_load(path.read_text())
    limits = ((doc or {}).get("/**") or {}).get("ros__parameters", {}).get("joint_limits")
    if not isinstance(limits, dict) or not limits:
        raise SystemExit(f"error: {path} has no '/**: ros__parameters: joint_limits' section")
    return {name: {k: float(v) for k, v in fields.items()} for name, fields in limits.items()}


def mcap_files(arg: str) -> list[pathlib.Path]:
    p = pathlib.Path(arg)
    if p.is_dir():
        files = sorted(p.glob("*.mcap"))
    elif p.is_file():
        files = [p]
    else:
        files = []
    if not files:
        raise SystemExit(f"error: {arg}: no .mcap file there")
    return files


def check(files: list[pathlib.Path], limits: dict) -> dict:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out = {}
    for topic in TOPICS:
        prev = None
        stats = {"pairs": 0, "velocity_violations": 0, "position_violations": 0, "worst": {}}
        for f in files:
            with open(f, "rb") as fh:
                reader = make_reader(fh, decoder_factories=[DecoderFactory()])
                for _schema, _channel, _message, msg in reader.iter_decoded_messages(topics=[topic],
                                                                                    log_time_order=False):
                    t = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec   # exact (ns)
                    q = dict(zip(msg.joint_names, msg.position))
                    for name, value in q.items():
                        lim = limits.get(name)
                        if lim is None:
                            raise SystemExit(f"error: {f}: joint {name!r} on {topic} has no limit in the file")
                        if not (lim["position_min"] - TOL <= value <= lim["position_max"] + TOL):
                            stats["position_violations"] += 1
                    if prev is not None and t > prev[0]:
                        dt = (t - prev[0]) * 1e-9
                        stats["pairs"] += 1
                        for name, value in q.items():
                            if name not in prev[1] or not (math.isfinite(value) and math.isfinite(prev[1][name])):
                                continue
                            step = abs(value - prev[1][name])
                            rate = step / dt
                            if rate > stats["worst"].get(name, 0.0):
                                stats["worst"][name] = rate
                            if step > limits[name]["velocity_max"] * dt + TOL:
                                stats["velocity_violations"] += 1
                    if prev is None or t > prev[0]:
                        prev = (t, q)
        out[topic] = stats
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("bags", nargs="+", help="bag folders or .mcap files (each checked on its own)")
    ap.add_argument("--params", default=str(pathlib.Path(__file__).resolve().parents[1] / "config" / "hexo_motion.yaml"))
    args = ap.parse_args(argv)
    limits = load_limits(pathlib.Path(args.params))
    total = 0
    for bag in args.bags:
        result = check(mcap_files(bag), limits)
        for topic, s in result.items():
            worst = ", ".join(f"{j} {r:.2f}/{limits[j]['velocity_max']:.1f}" for j, r in sorted(s["worst"].items()))
            n = s["velocity_violations"] + s["position_violations"]
            total += n
            print(f"{bag} {topic}: {s['pairs']} pairs, worst rate / limit (rad/s) [{worst}], "
                  f"velocity violations {s['velocity_violations']}, position violations {s['position_violations']}")
    print(f"total violations: {total}")
    return 1 if total else 0


if __name__ == "__main__":
    sys.exit(main())
