"""Runs the bridge's receive-path benchmark (hexo-can-bench, issue 3 section 6) over the REAL vcan0.

A benchmark prints, it does not pass or fail on speed: this only checks that it ran and printed
its figures, and writes them to results/vcan/can_bridge_bench.txt (in the VM; next to the
artifacts elsewhere) so that the vcan figures are reported separately from the host's. Named
to run before test_bridge_sim_vcan.py, while no other node loads the (slow) VM.
Short runs (0.5 s of bus traffic, 2 s of latency) keep it to about a minute under TCG.
"""
from __future__ import annotations

import os
import pathlib
import re
import shutil
import subprocess
import time

import vcanutil


def _out_path() -> pathlib.Path:
    arts = os.environ.get("HEXO_VCAN_ARTIFACTS")
    base = pathlib.Path(arts).parent if arts else vcanutil.artifacts_dir()
    return base / "can_bridge_bench.txt"


def test_can_bench_over_vcan_prints_figures(vcan):
    exe = shutil.which("hexo-can-bench")
    assert exe, "hexo-can-bench not on PATH (source tools/env.sh with the workspace built)"
    argv = [exe, "--interface", "socketcan", "--channel", vcan, "--ros", "--seconds", "0.5",
            "--latency-seconds", "2"]
    t0 = time.monotonic()
    res = subprocess.run(argv, capture_output=True, text=True, timeout=max(120.0, 40.0 * vcanutil.timeout_scale()))
    wall = time.monotonic() - t0
    where = "VM (TCG)" if vcanutil.in_vm() else "native"
    text = (f"# {' '.join(argv[1:])}\n# {where}, python slowdown x{vcanutil.timeout_scale():.1f}, "
            f"{wall:.1f} s wall\n{res.stdout}")
    _out_path().write_text(text + (f"\n# stderr:\n{res.stderr[-3000:]}" if res.returncode else ""))
    assert res.returncode == 0, f"hexo-can-bench failed ({res.returncode}):\n{res.stdout}\n{res.stderr[-3000:]}"
    decode = re.search(r"decode \(BridgeCore.handle, null sink\):\s+(\d+) frames/s", res.stdout)
    recv = re.search(r"socketcan recv \+ decode.*?:\s+(\d+) frames/s \((\d+) frames, (\d+) kernel drops\)", res.stdout)
    lat = re.search(r"latency .*: n=(\d+) p50=(\d+) us p99=(\d+) us", res.stdout)
    assert decode and recv and lat, f"figures missing from the output:\n{res.stdout}"
    assert int(decode.group(1)) > 0 and int(recv.group(2)) > 0 and int(lat.group(1)) > 0, res.stdout
    assert int(recv.group(3)) >= 0  # the kernel drop count is reported as a number
