"""Virtual subject profiles (body, walking-speed schedule, gait shape, variability) from YAML.

The profiles live in ``config/sim_subjects.yaml`` so a tester adds a subject by editing data.
Every field has a default describing a healthy, normative adult, so a profile only lists what
makes that subject different.
"""
from __future__ import annotations

import dataclasses
import os
import pathlib
from dataclasses import dataclass

import yaml

from hexo_common.config_paths import config_file


@dataclass(frozen=True)
class SubjectProfile:
    """One virtual wearer. Angles in rad, lengths in m, masses in kg, times in s."""

    name: str
    description: str = ""
    sex: str = "male"
    age_years: float = 25.0
    height_m: float = 1.75
    weight_kg: float = 70.0
    #: Walking speed over time: [[t_s, speed_m_s], ...], linear between points, held after the
    #: last point (a treadmill whose belt speed changes with a ramp).
    speed_schedule: tuple = ((0.0, 1.2),)
    #: Multiplies the stride frequency predicted from speed and leg length (a subject who takes
    #: quicker, shorter steps has cadence_scale > 1).
    cadence_scale: float = 1.0
    #: Gains on the deviation of each curve from its cycle mean (1 = normative range of motion).
    hip_gain: float = 1.0
    knee_gain: float = 1.0
    #: Gain on the knee loading-response flexion bump (~15 % of the cycle).
    knee_loading_gain: float = 1.0
    #: Constant offsets added to the joint angles (posture, e.g. a forward-leaning trunk).
    hip_offset_rad: float = 0.0
    knee_offset_rad: float = 0.0
    #: Added to the speed-dependent stance fraction (older/unstable walkers stand longer).
    stance_offset: float = 0.0
    #: RMS (rad) of this person's fixed individual deviation from the normative shape
    #: (harmonics 1-4, drawn from signature_seed: the same person for any simulation seed).
    signature_rad: float = 0.03
    signature_seed: int = 0
    #: Step-to-step variability: coefficient of variation of step duration, of the per-stride
    #: amplitude gains, and RMS (rad) of the per-stride shape perturbation (harmonics 1-3).
    stride_time_cv: float = 0.015
    amplitude_cv: float = 0.02
    shape_noise_rad: float = 0.008
    #: Probability per step of an irregular step (hesitation or lunge: duration x0.75-1.35 and
    #: a 3x shape perturbation), the 'unstable gait' parameter.
    irregular_step_prob: float = 0.0
    #: Left/right step-duration asymmetry: left step = (1 + a/2) x nominal, right = (1 - a/2) x.
    step_asymmetry: float = 0.0

    @property
    def leg_length_m(self) -> float:
        """Greater-trochanter height, 0.530 x body height (Winter's anthropometric table)."""
        return 0.530 * self.height_m

    def speed_at(self, t: float) -> float:
        """Commanded walking speed (m/s) at time t from the piecewise-linear schedule."""
        pts = self.speed_schedule
        if t <= pts[0][0]:
            return float(pts[0][1])
        for (t0, v0), (t1, v1) in zip(pts, pts[1:]):
            if t < t1:
                return float(v0 + (v1 - v0) * (t - t0) / (t1 - t0))
        return float(pts[-1][1])


_FIELDS = {f.name: f for f in dataclasses.fields(SubjectProfile)}


def default_subjects_path() -> pathlib.Path:
    """$HEXO_SIM_SUBJECTS (one file), else the installed config/sim_subjects.yaml of hexo_sim_node
    (hexo_common.config_paths.config_file's rule). Raises FileNotFoundError naming where it looked."""
    env = os.environ.get("HEXO_SIM_SUBJECTS")
    if env:
        return pathlib.Path(env)
    return config_file("hexo_sim_node", "sim_subjects.yaml")


def load_config(path=None) -> dict:
    """The whole YAML document (``subjects`` and ``exoskeleton`` sections)."""
    path = pathlib.Path(path) if path else default_subjects_path()
    with open(path) as fh:
        doc = yaml.safe_load(fh) or {}
    if not isinstance(doc.get("subjects"), dict):
        raise ValueError(f"{path}: missing a 'subjects:' mapping")
    return doc


def profile_from_dict(name: str, data: dict) -> SubjectProfile:
    """Validate one YAML entry and build its profile (unknown keys are an error, not ignored)."""
    data = dict(data or {})
    unknown = sorted(set(data) - set(_FIELDS))
    if unknown:
        raise ValueError(f"subject '{name}': unknown field(s) {unknown}; known: {sorted(_FIELDS)}")
    if "speed_schedule" in data:
        sched = data["speed_schedule"]
        if isinstance(sched, (int, float)):
            sched = [[0.0, float(sched)]]
        try:
            pts = tuple((float(t), float(v)) for t, v in sched)
        except (TypeError, ValueError):
            raise ValueError(f"subject '{name}': speed_schedule must be [[t_s, speed_m_s], ...], got {sched!r}") from None
        if not pts or any(b[0] <= a[0] for a, b in zip(pts, pts[1:])):
            raise ValueError(f"subject '{name}': speed_schedule times must be strictly increasing, got {pts}")
        if any(not (0.2 <= v <= 2.5) for _, v in pts):
            raise ValueError(f"subject '{name}': walking speeds must be within 0.2-2.5 m/s, got {pts}")
        data["speed_schedule"] = pts
    prof = SubjectProfile(name=name, **data)
    if not (1.0 <= prof.height_m <= 2.3):
        raise ValueError(f"subject '{name}': height_m={prof.height_m} outside 1.0-2.3 m")
    if not (20.0 <= prof.weight_kg <= 200.0):
        raise ValueError(f"subject '{name}': weight_kg={prof.weight_kg} outside 20-200 kg")
    if not (0.0 <= prof.irregular_step_prob <= 0.5):
        raise ValueError(f"subject '{name}': irregular_step_prob={prof.irregular_step_prob} outside 0-0.5")
    return prof


def load_subjects(path=None) -> dict[str, SubjectProfile]:
    doc = load_config(path)
    return {name: profile_from_dict(name, d) for name, d in doc["subjects"].items()}


def get_subject(name: str, path=None) -> SubjectProfile:
    subjects = load_subjects(path)
    if name not in subjects:
        raise KeyError(f"unknown subject '{name}'; available: {sorted(subjects)}")
    return subjects[name]
