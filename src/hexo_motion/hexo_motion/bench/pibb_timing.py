"""`hexo-bench pibb`: wall time of ONE complete PI^BB update for the exoskeleton's 4 joints.

Counted per update (nothing precomputed per update, everything the adapter node would do):
sampling K perturbations eps ~ N(0, Sigma), the K rollouts' trajectories (K x 4 joints x E steps),
their costs, the cost probabilities, the mean update and the covariance update (adaptation with
floor by default, the most expensive rule). The DMP + PI^2 update for the same problem (4 joints,
same N, E, K: ask, DMP rollouts, per-step costs, cost-to-go, per-step probabilities, projection,
time/basis-weighted average) is measured in the same run and the ratio reported.

Timings are per-update perf_counter deltas after a warm-up, median, 90th and 99th percentile in
microseconds. On a shared machine the p99 is dominated by the scheduler (other processes' time
slices, milliseconds), not by the update. Run single-threaded (the CLI sets OPENBLAS_NUM_THREADS=1 before numpy loads: for
these small matrices BLAS threads only add contention on a shared 2-core machine).
"""
from __future__ import annotations

import os
import platform
import time

import numpy as np

from ..core.pi2 import PI2, PI2Config
from ..core.pibb import PIBB, PIBBConfig
from ..core.policies import DMPPolicy, ProMPPolicy, TrackingTask, phase_grid


def gait_like_targets(num_joints: int, num_steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Start (Eq. 17) and target (Eq. 18) per joint, phase-shifted per joint so joints differ."""
    z = phase_grid(num_steps)
    start, target = [], []
    for j in range(num_joints):
        zz = z + j / (2.0 * num_joints)
        start.append(-np.cos(2 * np.pi * zz) + np.sin(2 * np.pi * zz) + np.cos(4 * np.pi * zz) + np.sin(4 * np.pi * zz))
        target.append(-0.5 * np.cos(2 * np.pi * zz) + np.sin(2 * np.pi * zz) + 0.5 * np.cos(4 * np.pi * zz)
                      + np.sin(4 * np.pi * zz))
    return np.array(start), np.array(target)


def _time_updates(step, repeats: int, warmup: int) -> np.ndarray:
    for _ in range(warmup):
        step()
    out = np.empty(repeats)
    clock = time.perf_counter
    for i in range(repeats):
        t0 = clock()
        step()
        out[i] = clock() - t0
    return out * 1e6


def _summary(us: np.ndarray) -> dict:
    return {"median_us": float(np.median(us)), "p90_us": float(np.percentile(us, 90)),
            "p99_us": float(np.percentile(us, 99)),
            "mean_us": float(us.mean()), "min_us": float(us.min()), "repeats": int(us.size)}


def pibb_update_fn(num_joints=4, num_basis=10, num_steps=150, rollouts=50, exploration="adapt", seed=0):
    start, target = gait_like_targets(num_joints, num_steps)
    policy = ProMPPolicy.from_trajectory(start, num_basis=num_basis, width=25.0 / num_basis ** 2)
    task = TrackingTask(target)
    opt = PIBB(policy.initial_parameters, 0.25 * np.ones(policy.num_params),
               PIBBConfig(rollouts, exploration=exploration), rng=seed)

    def step():
        _, cand = opt.ask()
        opt.tell(task.total_costs(policy.rollouts(cand)))
    return step


def pi2_update_fn(num_joints=4, num_basis=10, num_steps=150, rollouts=50, seed=0):
    start, target = gait_like_targets(num_joints, num_steps)
    policy = DMPPolicy.from_trajectory(start, num_basis=num_basis)
    task = TrackingTask(target)
    opt = PI2(policy.initial_parameters, 65.0 ** 2 * np.ones(policy.num_params), policy.basis_values,
              PI2Config(rollouts, exploration="decay"), rng=seed)

    def step():
        _, cand = opt.ask()
        opt.tell(task.step_costs(policy.rollouts(cand)))
    return step


def run(num_joints=4, num_basis=10, num_steps=150, rollouts=50, repeats=2000, warmup=100) -> dict:
    res = {
        "problem": {"joints": num_joints, "basis_per_joint": num_basis, "dim": num_joints * num_basis,
                    "steps_E": num_steps, "rollouts_K": rollouts},
        "machine": {"python": platform.python_version(), "numpy": np.__version__,
                    "openblas_threads": os.environ.get("OPENBLAS_NUM_THREADS", "unset"),
                    "cpus": os.cpu_count()},
    }
    for mode in ("adapt", "decay"):
        us = _time_updates(pibb_update_fn(num_joints, num_basis, num_steps, rollouts, mode), repeats, warmup)
        res[f"pibb_{mode}"] = _summary(us)
    us = _time_updates(pi2_update_fn(num_joints, num_basis, num_steps, rollouts), repeats, warmup)
    res["dmp_pi2"] = _summary(us)
    res["pibb"] = res["pibb_adapt"]
    res["ratio_dmp_pi2_over_pibb"] = res["dmp_pi2"]["median_us"] / res["pibb"]["median_us"]
    res["reference_us"] = {"dmpbbo_python_updater": 630.0, "paper_promp_pibb": 460000.0, "target_median": 150.0}
    return res


def format_text(res: dict) -> str:
    p = res["problem"]
    lines = [f"PI^BB update, {p['joints']} joints x {p['basis_per_joint']} basis = {p['dim']} params, "
             f"E = {p['steps_E']}, K = {p['rollouts_K']} (OPENBLAS_NUM_THREADS={res['machine']['openblas_threads']})"]
    for key, label in (("pibb_adapt", "ProMP + PI^BB (covariance adaptation)"), ("pibb_decay", "ProMP + PI^BB (decay)"),
                       ("dmp_pi2", "DMP + PI^2 (same problem)")):
        s = res[key]
        lines.append(f"  {label:40s} median {s['median_us']:8.1f} us   p90 {s['p90_us']:8.1f} us   p99 {s['p99_us']:8.1f} us")
    lines.append(f"  DMP-PI^2 / ProMP-PI^BB median ratio: {res['ratio_dmp_pi2_over_pibb']:.2f}x "
                 f"(dmpbbo's Python updater: ~630 us; target <= 150 us)")
    return "\n".join(lines)
