"""Joint limits of the commanded motion, bound to each joint BY NAME.

One place holds them: the `joint_limits` entry of the `/**` section of `config/hexo_motion.yaml`
(every node that reads the file sees the same values; the generator and the bridge both enforce
them). A limit is never looked up by a joint's position in a list: a model learnt with its joints
in another order, or a mapping that lists them differently, gets each joint's own limits.

    joint_limits:
      left_hip:  {position_min: -0.5, position_max: 1.2, velocity_max: 6.0, acceleration_max: 200.0}
      ...

Units: rad, rad/s, rad/s^2 (flexion positive, knee 0 = straight).
"""
from __future__ import annotations

import dataclasses
import math
import os
from typing import Iterable, Mapping, Sequence

import numpy as np

FIELDS = ("position_min", "position_max", "velocity_max", "acceleration_max")


class JointLimitsError(ValueError):
    """Limits missing, malformed, or not allowed (wider than the hardware's ranges)."""


@dataclasses.dataclass(frozen=True)
class JointLimit:
    """The envelope of one joint: position range (rad), |velocity| bound (rad/s), |acceleration|
    bound (rad/s^2) of the commanded position."""

    name: str
    position_min: float
    position_max: float
    velocity_max: float
    acceleration_max: float

    def __post_init__(self):
        for f in FIELDS:
            value = getattr(self, f)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise JointLimitsError(f"joint limit {self.name}.{f} must be a finite number, got {value!r}")
        if not self.position_min < self.position_max:
            raise JointLimitsError(f"joint limit {self.name}: position_min {self.position_min} must be below "
                                   f"position_max {self.position_max}")
        if not self.velocity_max > 0:
            raise JointLimitsError(f"joint limit {self.name}.velocity_max must be > 0, got {self.velocity_max}")
        if not self.acceleration_max > 0:
            raise JointLimitsError(f"joint limit {self.name}.acceleration_max must be > 0, got {self.acceleration_max}")


class JointLimits:
    """An immutable set of JointLimit, looked up by joint name."""

    def __init__(self, limits: Iterable[JointLimit]):
        self._by_name: dict[str, JointLimit] = {}
        for lim in limits:
            if lim.name in self._by_name:
                raise JointLimitsError(f"joint {lim.name!r} has two limit entries")
            self._by_name[lim.name] = lim

    @classmethod
    def from_mapping(cls, mapping: Mapping) -> "JointLimits":
        """From {joint: {position_min, position_max, velocity_max, acceleration_max}}; every field is
        required (a forgotten limit is an error, never a default)."""
        if not isinstance(mapping, Mapping) or not mapping:
            raise JointLimitsError(f"joint_limits must be a non-empty mapping joint -> limits, got {mapping!r}")
        out = []
        for name, entry in mapping.items():
            if not isinstance(entry, Mapping):
                raise JointLimitsError(f"joint_limits.{name} must be a mapping of {', '.join(FIELDS)}")
            missing = [f for f in FIELDS if f not in entry]
            unknown = sorted(set(entry) - set(FIELDS))
            if missing:
                raise JointLimitsError(f"joint_limits.{name} lacks {', '.join(missing)}")
            if unknown:
                raise JointLimitsError(f"joint_limits.{name} has unknown keys {unknown} (allowed: {', '.join(FIELDS)})")
            values = {}
            for f in FIELDS:
                v = entry[f]
                if isinstance(v, bool) or not isinstance(v, (int, float)):
                    raise JointLimitsError(f"joint_limits.{name}.{f} must be a number, got {v!r}")
                values[f] = float(v)
            out.append(JointLimit(str(name), **values))
        return cls(out)

    @classmethod
    def from_params_file(cls, path: str | os.PathLike) -> "JointLimits":
        """The `joint_limits` of the `/**` section of a ROS 2 parameter file (config/hexo_motion.yaml)."""
        import yaml

        try:
            with open(path) as fh:
                doc = yaml.safe_load(fh)
        except OSError as err:
            raise JointLimitsError(f"cannot read joint limits from {path}: {err.strerror}") from None
        except yaml.YAMLError as err:
            raise JointLimitsError(f"{path} is not valid YAML: {err}") from None
        try:
            section = doc["/**"]["ros__parameters"]["joint_limits"]
        except (KeyError, TypeError):
            raise JointLimitsError(f"{path} has no '/**: ros__parameters: joint_limits:' section") from None
        return cls.from_mapping(section)

    def to_mapping(self) -> dict:
        return {n: {f: getattr(lim, f) for f in FIELDS} for n, lim in self._by_name.items()}

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self._by_name)

    def __contains__(self, name: str) -> bool:
        return name in self._by_name

    def __getitem__(self, name: str) -> JointLimit:
        try:
            return self._by_name[name]
        except KeyError:
            raise JointLimitsError(f"no joint limits for joint {name!r} (limits exist for {list(self._by_name)})") from None

    def arrays(self, joint_names: Sequence[str]) -> dict[str, np.ndarray]:
        """Each field as an array in the order of `joint_names` (looked up by name)."""
        rows = [self[j] for j in joint_names]
        return {f: np.array([getattr(r, f) for r in rows], dtype=float) for f in FIELDS}

    def require_within(self, ranges: Mapping[str, tuple[float, float, float]], what: str) -> None:
        """Refuse limits wider than a device's ranges: {joint: (position_lo, position_hi, |velocity| max)}.

        Raises JointLimitsError naming every joint and bound that is wider (the bridge calls this
        with the DBC ranges of its command signals: a limit the frame cannot carry is a config error)."""
        problems = []
        for joint, (plo, phi, vmax) in ranges.items():
            lim = self[joint]
            if lim.position_min < plo:
                problems.append(f"{joint}.position_min {lim.position_min} < {what} {plo}")
            if lim.position_max > phi:
                problems.append(f"{joint}.position_max {lim.position_max} > {what} {phi}")
            if lim.velocity_max > vmax:
                problems.append(f"{joint}.velocity_max {lim.velocity_max} > {what} {vmax}")
        if problems:
            raise JointLimitsError("joint limits wider than the " + what + ": " + "; ".join(problems))
