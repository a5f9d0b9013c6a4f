"""Replay a held-out walk through the gait-phase and adapter logic; report like paper Table 3.

What runs is the live graph's code, without the transport:

* segmentation.py: heel strikes from the shoe forces with core.gait_event_detection (the gait-phase node),
  cycles checked with online_adapter.validate_cycle (the adapter node);
* ProMP-PI^BB: :class:`~hexo_motion.core.cycle_adapter.GaitAdapter`, the adapter node's own core
  (the same object the node builds from the same AdapterConfig and seed), its ``update_on_cycle``
  at every usable cycle;
* DMP-PI^2 baseline side by side: per leg one rhythmic DMP per joint (N = 20, the paper's
  choice) fitted to the mean training cycle stored in the model, PI^2 (core.pi2, K = the same
  number of rollouts, per-step costs Eq. 13 against the same resampled measured cycle, same
  number of iterations per cycle), exploration covariance = covariance of the DMP weights of the
  training cycles (learn.py).

Definitions (printed with every report):

* R of cycle c (per joint) = Eq. 14 RMSE between the reference IN EFFECT during cycle c (weights
  after the updates on all earlier cycles; what the generator sent) and the measured cycle c, on
  the E phase steps. This is the adapter's ``cost_before`` of the update on cycle c: an
  out-of-sample error, never the in-sample fit of the update itself.
* before adaptation = R of the first usable cycle (the offline model's mean trajectory).
* after adaptation = median R over the last 5 usable cycles.
* convergence cycle = the first cycle whose R is inside the band [0, after + max(10 % of after,
  0.01 rad, 3 sigma)] and from which the running median of R over 3 cycles never leaves the band
  until the end of the walk (1 = already converged on the first cycle; "-" = never, or fewer
  than 6 usable cycles); sigma = 1.4826 x the median absolute deviation of R over the second
  half of the walk (a robust estimate of the wearer's own cycle-to-cycle scatter of R). Why this
  band: docs/decisions.md, "Before, after, convergence: a band with a floor".
* update time = median computation time of one update (ms).

Runs not walked under control (issue 8): a bag recorded while the graph commanded the drives
(it has /hexo/reference or a /hexo/status that shows the drives enabled) is accounted first
(demo.control: safe stops, operator resets, interlock trips, held and envelope-limited samples).
A run with a safe stop is refused as a whole ("this run safe-stopped (N times: ...)", no table
row), and in the other runs every cycle that overlaps a held reference sample, a safe stop or the
time before the drives were enabled is refused like any unusable cycle (its reason is listed).
A plain recording (no reference, drives never enabled: the zero-force walks the model is learnt
from, imported real walks) is evaluated as it is.
"""
from __future__ import annotations

import json
import math
import time

import numpy as np

from hexo_common.joints import LEG_LABEL, LEGS

from ..core.cycle_adapter import GaitAdapter
from ..core.leg_blocks import leg_blocks
from ..core.online_adapter import AdapterConfig, CycleTarget
from ..core.pi2 import PI2, PI2Config
from ..core.policies import DMPPolicy, TrackingTask
from ..core.costs import trajectory_rmse
from ..core.cycles import resample_cycle
from .segmentation import detect_cycles, leg_cycles, read_walk

from ..core.tracking_metrics import DEFINITIONS, series_summary  # noqa: F401  (one definition, re-exported)


class DmpBaseline:
    """DMP-PI^2 for one leg (module docstring), with the LegAdapter-like update_on_resampled."""

    def __init__(self, mean_cycle: np.ndarray, weight_cov: np.ndarray, config: AdapterConfig, num_basis: int,
                 rng=None):
        target_e = config.num_steps
        if mean_cycle.shape[0] != target_e:
            mean_cycle = resample_cycle(mean_cycle, target_e)
        self.config = config
        self.target = CycleTarget(config.target_memory)
        self.policy = DMPPolicy.from_trajectory(mean_cycle.T, num_basis=num_basis)
        self.opt = PI2(self.policy.initial_parameters, weight_cov, self.policy.basis_values,
                       PI2Config(num_rollouts=config.pibb.num_rollouts), rng=rng)

    def update_on_resampled(self, desired: np.ndarray):
        """The same target as the ProMP adapter's (CycleTarget); R against the measured cycle."""
        start = time.perf_counter()
        task = TrackingTask(self.target.add(desired).T)
        before = trajectory_rmse(self.policy.trajectory(self.opt.mean), desired.T)
        for _ in range(self.config.iterations_per_cycle):
            _eps, cand = self.opt.ask()
            self.opt.tell(task.step_costs(self.policy.rollouts(cand)))
        after = trajectory_rmse(self.policy.trajectory(self.opt.mean), desired.T)
        return before, after, time.perf_counter() - start


def _stored_leg_key(per_leg: dict, leg: str) -> str | None:
    """The key of `leg` in a model file's per-leg metadata: "left"/"right", or the "L"/"R" labels
    of model files written before the one leg vocabulary (None = not stored)."""
    for key in (leg, LEG_LABEL[leg]):
        if key in per_leg:
            return key
    return None


def dmp_baselines(model, config: AdapterConfig, seed: int = 0) -> dict | None:
    data = model.metadata.get("dmp_baseline")
    if not data:
        return None
    seeds = np.random.SeedSequence(int(seed) + 1_000_003).spawn(len(LEGS))
    mean_cycle = np.asarray(data["mean_cycle"], dtype=float)
    blocks = leg_blocks(model.joint_names, model.num_basis)
    out = {}
    for leg, s in zip(LEGS, seeds):
        key = _stored_leg_key(data["weight_cov"], leg)
        if leg not in blocks or key is None:
            continue
        out[leg] = DmpBaseline(mean_cycle[:, blocks[leg].joints], np.asarray(data["weight_cov"][key]), config,
                               int(data["num_basis"]), rng=np.random.default_rng(s))
    return out


def _short(joint: str) -> str:
    return joint.split("_", 1)[1] if "_" in joint else joint


def _uncontrolled(control: dict | None, t0: float, t1: float) -> str:
    """Why the span [t0, t1) was not walked under control ('' = it was), from a control summary."""
    if not control or not control.get("closed_loop"):
        return ""
    for lo, hi, label in control["_intervals"]:
        if lo < t1 and hi > t0:
            return f"not walked under control: {label}"
    held = control.get("_held_t")
    if held is not None and len(held):
        n = int(np.searchsorted(held, t1, "left") - np.searchsorted(held, t0, "left"))
        if n:
            return f"not walked under control: reference held ({n} samples)"
    return ""


def _base(walk, seed, config, control) -> dict:
    out = {"bag": walk.name, "subject": walk.subject, "custom_data": walk.custom_data, "seed": seed,
           "config": {"num_steps": config.num_steps, "iterations_per_cycle": config.iterations_per_cycle,
                      "exploration_scale": config.exploration_scale, "target_memory": config.target_memory,
                      "num_rollouts": config.pibb.num_rollouts},
           "definitions": DEFINITIONS}
    if control is not None:
        from ..demo.control import public
        out["control"] = public(control)
    return out


def evaluate_walk(model, walk, config: AdapterConfig | None = None, seed: int = 0, baseline: bool = True,
                  control: dict | None = None) -> dict:
    """Evaluate a BagWalk (see evaluate_bag). ``control``: the run's demo.control summary (None =
    not known: evaluated as a recording)."""
    config = config or AdapterConfig()
    if control is not None:
        from ..demo.control import refusal
        why = refusal(control, "run") if control.get("closed_loop") else None
        if why:
            return _base(walk, seed, config, control) | {"refused": why, "event_source": None, "legs": {}}
    spans, source = detect_cycles(walk)
    cycles = leg_cycles(walk, spans, config)
    adapter = GaitAdapter(model, config, seed=seed)
    dmps = dmp_baselines(model, config, seed) if baseline else None
    legs_out = {}
    for leg in adapter.legs:
        rows, rejected = [], []
        for c in cycles.get(leg, []):
            if not c.usable:
                rejected.append({"cycle": c.span.index, "t_start": c.span.t_start, "reason": c.reason})
                continue
            why = _uncontrolled(control, c.span.t_start, c.span.t_end)
            if why:
                rejected.append({"cycle": c.span.index, "t_start": c.span.t_start, "reason": why})
                continue
            res = adapter.update_on_cycle(leg, c.times, c.q, None, c.span.t_start, c.span.t_end, c.span.index)
            if res.kind != "updated":                         # cannot happen after leg_cycles; kept honest
                rejected.append({"cycle": c.span.index, "t_start": c.span.t_start, "reason": res.reason})
                continue
            row = {"cycle": c.span.index, "t_start": c.span.t_start, "duration": c.span.t_end - c.span.t_start,
                   "samples": int(len(c.times)),
                   "promp": {"before": res.cost_before.tolist(), "after": res.cost_after.tolist(),
                             "update_time": res.update_time, "converged_flag": bool(res.converged)}}
            if dmps and leg in dmps:
                b, a, dt = dmps[leg].update_on_resampled(c.resampled)
                row["dmp"] = {"before": b.tolist(), "after": a.tolist(), "update_time": dt}
            rows.append(row)
        summary = {}
        for method in ("promp", "dmp"):
            if not rows or method not in rows[0]:
                continue
            r = np.array([row[method]["before"] for row in rows])          # (n, J_leg)
            summary[method] = {
                _short(j): series_summary(r[:, k]) | {
                    "update_time_ms": float(np.median([row[method]["update_time"] for row in rows]) * 1e3)}
                for k, j in enumerate(adapter.joint_names(leg))}
        legs_out[leg] = {"joints": adapter.joint_names(leg), "cycles": rows, "rejected": rejected, "summary": summary}
    return _base(walk, seed, config, control) | {"event_source": source, "legs": legs_out}


def evaluate_bag(model, bag_path, config: AdapterConfig | None = None, seed: int = 0, baseline: bool = True,
                 limits=None) -> dict:
    """Replay one bag through the gait-phase core + LegAdapter (and the DMP-PI^2 baseline).

    Returns a JSON-serialisable dict: per leg the per-cycle R before/after of both methods, the
    refused cycles with reasons, and per joint the Table-3 summary (module docstring); ``control``
    the run's command-path accounting and, for a run with a safe stop, ``refused`` (no legs)."""
    from ..demo import control as ctl

    walk = read_walk(bag_path, model.joint_names)
    summary = ctl.summarize(ctl.read_control(bag_path), limits if limits is not None else ctl.load_limits())
    return evaluate_walk(model, walk, config, seed, baseline, control=summary)


# ----------------------------------------------------------------------------- formatting
def _pair(summary: dict, key: str, fmt: str) -> str:
    vals = []
    for j in ("hip", "knee"):
        v = summary.get(j, {}).get(key)
        if v is None or (isinstance(v, float) and not math.isfinite(v)):
            vals.append("-")
        elif key == "convergence_cycle":
            vals.append(_ordinal(v))
        else:
            vals.append(format(v, fmt))
    return "/".join(vals)


def _ordinal(n: int) -> str:
    return f"{n}{'th' if 10 <= n % 100 <= 20 else {1: 'st', 2: 'nd', 3: 'rd'}.get(n % 10, 'th')}"


TABLE_HEADER = ("| subject | leg | cycles | before DMP | before ProMP | after DMP-PI2 | after ProMP-PIBB | "
                "conv. DMP-PI2 | conv. ProMP-PIBB | update ms DMP/ProMP |")


def table_row(label: str, leg: str, result_leg: dict, count: int | None = None) -> str:
    """One markdown row; ``count`` replaces the number of cycles (e.g. walks of a LOSO unit)."""
    s = result_leg["summary"]
    p, d = s.get("promp", {}), s.get("dmp", {})
    n = len(result_leg["cycles"]) if count is None else count
    ms = lambda m: np.median([m[j]["update_time_ms"] for j in m]) if m else math.nan  # noqa: E731
    return (f"| {label} | {leg} | {n} | {_pair(d, 'before', '.3f')} | {_pair(p, 'before', '.3f')} | "
            f"{_pair(d, 'after', '.3f')} | {_pair(p, 'after', '.3f')} | {_pair(d, 'convergence_cycle', '')} | "
            f"{_pair(p, 'convergence_cycle', '')} | {ms(d):.2f}/{ms(p):.2f} |")


def control_line(res: dict) -> str | None:
    """One line of a run's command-path accounting (None for a plain recording)."""
    c = res.get("control")
    if not c or not c.get("closed_loop"):
        return None
    reasons = ", ".join(f"{r} x{n}" for r, n in c["safe_stop_reasons"].items())
    return (f"- {res['bag']}: closed-loop run; safe stops {c['safe_stops']}" + (f" ({reasons})" if reasons else "")
            + f", interlock trips {c['interlock_trips']}, operator resets {c['operator_resets']}, held reference "
            f"samples {c['held']} of {c['references']}, envelope-limited samples generator {c['generator_limited']} / "
            f"bridge {c['bridge_limited']}, envelope violations {c['violations']}")


def format_report(results: list, legs=LEGS) -> str:
    """Markdown Table-3-like report (hip/knee per cell) of evaluate_bag results, with definitions.

    A run that was not under control (a safe stop) gets "this run safe-stopped (...)" instead of
    its rows; no table at all when no run was under control."""
    lines = [TABLE_HEADER, "|" + "---|" * (TABLE_HEADER.count("|") - 1)]
    for res in results:
        for leg in legs:
            if leg in res["legs"]:
                lines.append(table_row(res["bag"], LEG_LABEL[leg], res["legs"][leg]))
    if len(lines) == 2:
        lines = ["(no run walked under control: no table)"]
    refused = [f"- {res['bag']}: {res['refused']}: no result from it" for res in results if res.get("refused")]
    accounted = [x for x in (control_line(res) for res in results) if x]
    if refused or accounted:
        lines += ["", "Command path of the closed-loop runs (only cycles walked under control are scored):",
                  *refused, *accounted]
    lines.append("")
    lines.append("RMSE in rad, hip/knee. Definitions:")
    for k, v in DEFINITIONS.items():
        lines.append(f"- {k}: {v}")
    rej = [(res["bag"], leg, r) for res in results for leg, lg in res["legs"].items() for r in lg["rejected"]]
    if rej:
        lines.append(f"- refused cycles: {len(rej)} (" + "; ".join(
            f"{b}:{leg}{r['cycle']} {r['reason']}" for b, leg, r in rej[:5]) + (" ..." if len(rej) > 5 else "") + ")")
    return "\n".join(lines)


def to_json(results) -> str:
    def clean(x):
        if isinstance(x, dict):
            return {str(k): clean(v) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [clean(v) for v in x]
        if isinstance(x, (np.floating, float)):
            return float(x) if math.isfinite(x) else None
        if isinstance(x, np.integer):
            return int(x)
        return x
    return json.dumps(clean(results), indent=1)
