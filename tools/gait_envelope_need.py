#!/usr/bin/env python3
"""Velocity and acceleration real walkers need, per joint (the measurement behind the joint
limits' velocity_max/acceleration_max in config/hexo_motion.yaml; docs/decisions.md).

    python tools/gait_envelope_need.py [gait data folder]    # in `make shell`; default: the folder of
                                                             # hexo_motion.datasets.gait_data.gait_data_dir()
"""
import collections
import csv
import pathlib
import sys

import numpy as np


def main() -> int:
    if len(sys.argv) > 1:
        root = pathlib.Path(sys.argv[1])
    else:
        from hexo_motion.datasets.gait_data import gait_data_dir
        root = gait_data_dir()
    path = root / "nonan_gaitprint_timeseries.csv"
    if not path.exists():
        print(f"no gait data at {root}: nothing measured")
        return 0
    walks = collections.defaultdict(list)
    for r in csv.DictReader(open(path)):
        walks[(r["subject"], r["side"])].append((float(r["hip_flexion_rad"]), float(r["knee_flexion_rad"])))
    for key, rows in sorted(walks.items()):
        x = np.array(rows)
        out = []
        for j, name in enumerate(("hip", "knee")):
            xs = np.convolve(x[:, j], np.ones(5) / 5, mode="same")        # 25 ms at 200 Hz
            v = np.gradient(xs, 1 / 200)
            a = np.gradient(v, 1 / 200)
            out.append(f"{name} |v| max {np.abs(v[10:-10]).max():.1f} rad/s, |a| max {np.abs(a[10:-10]).max():.0f} rad/s^2")
        print(f"{key[0]} {key[1]}: " + "; ".join(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
