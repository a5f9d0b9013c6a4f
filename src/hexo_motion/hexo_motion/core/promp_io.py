"""Versioned, human-readable ProMP model files (JSON) with strict validation on load.

A model file drives the references sent to motors strapped to a person, so loading checks
everything a bad file could get wrong and refuses it with a message that names the file and the
problem (:class:`ModelFileError`, a ValueError). Saving is atomic (temporary file in the same
folder, fsync, os.replace), so a crash never leaves a half-written model behind.

Format ``hexo_motion.promp`` version 1 (all angles radians)::

    {
      "format": "hexo_motion.promp",
      "version": 1,
      "joint_names": ["left_hip", "left_knee"],
      "num_basis": 10,
      "width": 0.25,                # von Mises h, exp(cos(2 pi (z - c)) / h)
      "ridge": 0.01,                # Eq. 8 lambda used for learning
      "num_demos": 30,
      "mean_w": [[... N ...], [... N ...]],          # one row of N weights per joint
      "cov_w": [[... J*N ...], ... J*N rows ...],     # full covariance, stacked joint by joint
      "obs_noise_var": [ ... J ... ],                 # Sigma_y, position variance per joint (rad^2)
      "metadata": {"source_bags": [...], ...}         # free JSON object
    }
"""
from __future__ import annotations

import json
import math
import os
import pathlib
import tempfile
from typing import Callable, NoReturn

import numpy as np

from .promp import ProMP

FORMAT_NAME = "hexo_motion.promp"
FORMAT_VERSION = 1
SYMMETRY_RTOL = 1e-9


class ModelFileError(ValueError):
    """A ProMP model file (or dict) that cannot be used; the message names file and problem."""


def _jsonable(value):
    """Metadata to plain JSON types (numpy scalars/arrays, tuples, paths)."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, pathlib.PurePath):
        return str(value)
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"metadata value {value!r} is not finite (JSON cannot hold it)")
    if value is None or isinstance(value, (str, int, float, bool)):
        return value
    raise ValueError(f"metadata value {value!r} of type {type(value).__name__} is not JSON-serialisable")


def to_dict(model: ProMP) -> dict:
    """The version-1 JSON document of a model (plain lists, exact float round trip)."""
    J, N = model.num_joints, model.num_basis
    return {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "joint_names": list(model.joint_names),
        "num_basis": N,
        "width": model.width,
        "ridge": model.ridge,
        "num_demos": model.num_demos,
        "mean_w": model.mean_w.reshape(J, N).tolist(),
        "cov_w": model.cov_w.tolist(),
        "obs_noise_var": model.obs_noise.tolist(),
        "metadata": _jsonable(model.metadata),
    }


def save(model: ProMP, path) -> pathlib.Path:
    """Write ``model`` to ``path`` atomically; returns the path."""
    path = pathlib.Path(path)
    text = json.dumps(to_dict(model), indent=1, allow_nan=False) + "\n"
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return path


def load(path) -> ProMP:
    """Read and validate a model file; raises ModelFileError naming the file and the problem."""
    path = pathlib.Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ModelFileError(f"{path}: cannot read ProMP model file ({exc})") from None
    try:
        doc = json.loads(text, parse_constant=_reject_constant)
    except (json.JSONDecodeError, ValueError) as exc:
        raise ModelFileError(f"{path}: not valid JSON ({exc})") from None
    return from_dict(doc, source=str(path))


def _reject_constant(name):
    raise ValueError(f"non-finite number {name} is not allowed")


def from_dict(doc, source: str = "<model dict>") -> ProMP:
    """Validate a version-1 document and build the ProMP (see :func:`load`)."""
    def fail(problem: str) -> NoReturn:
        raise ModelFileError(f"{source}: {problem}")

    if not isinstance(doc, dict):
        fail(f"expected a JSON object, got {type(doc).__name__}")
    if doc.get("format") != FORMAT_NAME:
        fail(f"not a ProMP model file: format is {doc.get('format')!r}, expected {FORMAT_NAME!r}")
    version = doc.get("version")
    if version != FORMAT_VERSION or isinstance(version, bool):
        fail(f"unsupported format version {version!r} (this software reads version {FORMAT_VERSION})")
    required = ("joint_names", "num_basis", "width", "ridge", "num_demos", "mean_w", "cov_w",
                "obs_noise_var")
    missing = [k for k in required if k not in doc]
    if missing:
        fail(f"missing field(s) {', '.join(missing)}")

    names = doc["joint_names"]
    if (not isinstance(names, list) or not names
            or not all(isinstance(n, str) and n for n in names)):
        fail("joint_names must be a non-empty list of non-empty strings")
    if len(set(names)) != len(names):
        fail(f"joint_names are not unique: {names}")
    N = doc["num_basis"]
    if not isinstance(N, int) or isinstance(N, bool) or N < 1:
        fail(f"num_basis must be a positive integer, got {N!r}")
    for key, positive in (("width", True), ("ridge", False)):
        v = doc[key]
        if (not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v)
                or v < 0 or (positive and v == 0)):
            fail(f"{key} must be a finite {'positive' if positive else 'non-negative'} number, got {v!r}")
    num_demos = doc["num_demos"]
    if not isinstance(num_demos, int) or isinstance(num_demos, bool) or num_demos < 0:
        fail(f"num_demos must be a non-negative integer, got {num_demos!r}")
    metadata = doc.get("metadata", {})
    if not isinstance(metadata, dict):
        fail(f"metadata must be a JSON object, got {type(metadata).__name__}")

    J = len(names)
    D = J * N
    shape_note = f"{J} joints x {N} basis"
    mean = _numbers(doc["mean_w"], "mean", fail)
    if mean.size != D:
        fail(f"mean has {mean.size} entries, expected {D} = {shape_note}")
    if mean.shape != (J, N):
        fail(f"mean must be {J} rows (one per joint) of {N} weights, got shape {mean.shape}")
    cov = _numbers(doc["cov_w"], "covariance", fail)
    if cov.shape != (D, D):
        fail(f"covariance has shape {cov.shape}, expected ({D}, {D}) = {shape_note}")
    noise = _numbers(doc["obs_noise_var"], "observation noise", fail)
    if noise.shape != (J,):
        fail(f"observation noise has {noise.size} entries, expected one variance per joint ({J})")
    for label, arr in (("mean", mean), ("covariance", cov), ("observation noise", noise)):
        if not np.all(np.isfinite(arr)):
            fail(f"{label} contains NaN or infinite values")
    if np.any(noise <= 0):
        fail("observation noise variances must be positive")
    scale = max(float(np.max(np.abs(cov))), np.finfo(float).tiny)
    asym = float(np.max(np.abs(cov - cov.T)))
    if asym > SYMMETRY_RTOL * scale:
        fail(f"covariance is not symmetric (largest |C - C^T| = {asym:.3g})")
    try:
        chol = np.linalg.cholesky(cov)
    except np.linalg.LinAlgError:
        fail("covariance is not positive definite")
    try:
        return ProMP(names, N, float(doc["width"]), float(doc["ridge"]), mean.reshape(-1), cov,
                     noise, num_demos, metadata, _chol=chol)
    except ValueError as exc:  # anything ProMP itself rejects, still naming the file
        fail(str(exc))


def _numbers(value, label: str, fail: Callable[[str], NoReturn]) -> np.ndarray:
    """A (nested) JSON list of numbers as a float array, refusing ragged lists and non-numbers."""
    def check(v):
        if isinstance(v, list):
            for item in v:
                check(item)
        elif isinstance(v, bool) or not isinstance(v, (int, float)):
            fail(f"{label} contains a non-number {v!r}")
    check(value)
    try:
        return np.array(value, dtype=float)
    except ValueError:
        fail(f"{label} is a ragged list (rows of different lengths)")
