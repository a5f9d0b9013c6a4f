"""Readers for the real gait recordings of the shared data folder (see its README), found by
:func:`gait_data_dir`.

The files are tidy CSV (one row per sample, key columns subject/trial/side). These loaders turn
them into small frozen dataclasses, one per subject/trial/side (the side as the leg, "left" or
"right"), holding numpy arrays sorted by
time, so that the heel-strike validation, the bag importer and the evaluation all read the data
the same way. Pure python + numpy (no pandas in the venv); files are parsed once per process
(cached by path and modification time).

Real data is imperfect, so the helpers here also cope with what the README warns about:

* partial first/last cycles: :func:`complete_cycles` keeps only heel strike -> heel strike spans;
  samples before the first and after the last strike are never a cycle;
* sensor offsets: :func:`estimate_still_offset` finds the quietest window of an IMU stream (the
  wearer standing still) and returns its mean, e.g. a gyroscope bias;
* missing values: empty numeric cells become NaN (e.g. ``speed_m_s`` of the overground walks).

Bad input raises ``ValueError`` naming the file, the row and the column.
"""
from __future__ import annotations

import csv
import functools
import gzip
import io
import os
import pathlib
from dataclasses import dataclass

import numpy as np
from hexo_common.joints import LEG_LABEL

NONAN_FILE = "nonan_gaitprint_timeseries.csv"
GAIT_SIGNATURES_FILE = "gait_signatures_phaseavg.csv"
FDA_BOYS_FILE = "fda_gait_39boys.csv"
IPOL_EVENTS_FILE = "ipol_imu_foot_events.csv"
IPOL_RAW_FILE = "ipol_imu_foot_raw.csv.gz"

IPOL_RATE_HZ = 100.0
NONAN_RATE_HZ = 200.0

Key = tuple  # (subject: str, trial: int, side: "left" | "right")
GAIT_DATA_ENV = "HEXO_GAIT_DATA"
REPO_MARKER = pathlib.Path("tools") / "env.sh"


def gait_data_dir() -> pathlib.Path:
    """The folder of the shared gait data sets (it may not exist: callers report that).

    The one rule: ``$HEXO_GAIT_DATA`` when set, else ``<repository>/../shared/data/gait``, the
    repository being the nearest folder above this module that holds ``tools/env.sh`` (the source
    tree, or the workspace's install folder inside it). Raises FileNotFoundError when the variable
    is unset and the module lives outside a repository (an install elsewhere)."""
    env = os.environ.get(GAIT_DATA_ENV)
    if env:
        return pathlib.Path(env)
    here = pathlib.Path(__file__).resolve()
    for folder in here.parents:
        if (folder / REPO_MARKER).is_file():
            return folder.parent / "shared" / "data" / "gait"
    raise FileNotFoundError(f"{here} is not inside the repository: set {GAIT_DATA_ENV} to the gait data folder")


# ----------------------------------------------------------------------------- raw CSV parsing
def _open_text(path: pathlib.Path):
    if path.suffix == ".gz":
        return io.TextIOWrapper(gzip.open(path, "rb"), encoding="utf-8", newline="")
    return open(path, encoding="utf-8", newline="")


class _Table:
    """Columns of one CSV file, parsed on demand with numpy's C parser and kept.

    String columns come from ``np.loadtxt(dtype=str)``; numeric columns from the float parser,
    falling back to a cell-by-cell conversion (blank -> NaN, bad cell -> an error naming it)."""

    def __init__(self, path: pathlib.Path, header: list[str], body: list[str]):
        self.path, self.header, self._body = path, header, body
        self._index = {name: i for i, name in enumerate(header)}
        self._str: dict[str, np.ndarray] = {}
        self._float: dict[str, np.ndarray | None] = {}

    def __contains__(self, name) -> bool:
        return name in self._index

    def __iter__(self):
        return iter(self.header)

    def __len__(self) -> int:
        return len(self.header)

    def __getitem__(self, name: str) -> np.ndarray:
        if name not in self._str:
            if not self._body:
                arr = np.array([], dtype=str)
            else:
                arr = np.loadtxt(self._body, delimiter=",", usecols=[self._index[name]], dtype=str,
                                 ndmin=1, comments=None, quotechar='"')
            arr.setflags(write=False)
            self._str[name] = arr
        return self._str[name]

    def prefetch_floats(self, names) -> None:
        """Parse several numeric columns in one pass (falls back per column on a bad cell)."""
        todo = [n for n in names if n in self._index and n not in self._float]
        if not todo or not self._body:
            return
        try:
            block = np.loadtxt(self._body, delimiter=",", usecols=[self._index[n] for n in todo],
                               ndmin=2, comments=None)
        except ValueError:
            return
        for j, n in enumerate(todo):
            col = np.ascontiguousarray(block[:, j])
            col.setflags(write=False)
            self._float[n] = col

    def floats(self, name: str):
        """The column as float64 when every cell parses, else None."""
        if name not in self._float:
            try:
                arr = (np.loadtxt(self._body, delimiter=",", usecols=[self._index[name]], ndmin=1,
                                  comments=None) if self._body else np.array([], dtype=float))
                arr.setflags(write=False)
            except ValueError:
                arr = None
            self._float[name] = arr
        return self._float[name]


@functools.lru_cache(maxsize=16)
def _read_table_cached(path_str: str, mtime_ns: int) -> _Table:
    path = pathlib.Path(path_str)
    with _open_text(path) as fh:
        lines = fh.read().splitlines()
    if not lines:
        raise ValueError(f"{path}: empty file (no header row)")
    header = [h.strip() for h in next(csv.reader([lines[0]]))]
    body = [ln for ln in lines[1:] if ln.strip()]
    commas = len(header) - 1
    bad = next((i for i, ln in enumerate(body) if ln.count(",") != commas), None)
    if bad is not None and '"' not in body[bad]:
        raise ValueError(f"{path}: data row {bad + 1}: expected {len(header)} columns "
                         f"({','.join(header)}), got {body[bad].count(',') + 1}")
    return _Table(path, header, body)


def read_table(path) -> _Table:
    """The columns of a CSV (optionally .gz) file: ``table[name]`` is a string array."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"gait data file not found: {path}")
    return _read_table_cached(str(path.resolve()), os.stat(path).st_mtime_ns)


def _require(cols: dict, path, names) -> None:
    missing = [n for n in names if n not in cols]
    if missing:
        raise ValueError(f"{path}: missing column(s) {missing}; found {sorted(cols)}")


def _numerics(cols, path, names) -> dict[str, np.ndarray]:
    if isinstance(cols, _Table):
        cols.prefetch_floats(names)
    return {n: _numeric(cols, path, n) for n in names}


def _numeric(cols, path, name: str, dtype=float) -> np.ndarray:
    fast = cols.floats(name) if isinstance(cols, _Table) else None
    if fast is not None:
        if dtype is float:
            return fast
        if np.all(np.isfinite(fast)) and np.all(fast == np.round(fast)):
            return fast.astype(dtype)
    raw = cols[name]
    blank = np.char.str_len(np.char.strip(raw)) == 0
    if dtype is float:
        out = np.full(raw.shape, np.nan)
        try:
            out[~blank] = raw[~blank].astype(float)
        except ValueError:
            bad = next(i for i, v in enumerate(raw) if v.strip() and not _is_float(v))
            raise ValueError(f"{path}: row {bad + 2} column {name!r}: not a number: {raw[bad]!r}") from None
        return out
    if blank.any():
        bad = int(np.flatnonzero(blank)[0])
        raise ValueError(f"{path}: row {bad + 2} column {name!r}: empty integer cell")
    try:
        return raw.astype(float).astype(dtype)
    except ValueError:
        bad = next(i for i, v in enumerate(raw) if not _is_float(v))
        raise ValueError(f"{path}: row {bad + 2} column {name!r}: not a number: {raw[bad]!r}") from None


def _is_float(text: str) -> bool:
    try:
        float(text)
        return True
    except ValueError:
        return False


def _groups(cols: dict, path, key_names: tuple[str, ...], sort_by: str | None):
    """Yield (key, row_indices) per distinct key, in order of first appearance, rows sorted."""
    codes = np.zeros(len(cols[key_names[0]]), dtype=np.int64)
    levels = []
    for k in key_names:
        uniq, inv = np.unique(np.char.strip(cols[k]), return_inverse=True)
        codes = codes * len(uniq) + inv
        levels.append(uniq)
    order = np.argsort(codes, kind="stable")
    sorted_codes = codes[order]
    bounds = np.flatnonzero(np.diff(sorted_codes)) + 1
    blocks = np.split(order, bounds) if order.size else []
    blocks.sort(key=lambda rows: rows[0])               # order of first appearance
    order_sort = _numeric(cols, path, sort_by) if sort_by else None
    for rows in blocks:
        if order_sort is not None:
            rows = rows[np.argsort(order_sort[rows], kind="stable")]
        key = tuple(str(np.char.strip(cols[k][rows[0]])) for k in key_names)
        yield key, rows


def _trial_number(text: str, path) -> int:
    try:
        return int(float(text))
    except ValueError:
        raise ValueError(f"{path}: trial {text!r} is not an integer") from None


_LEG_OF_SIDE = {label: leg for leg, label in LEG_LABEL.items()}


def _side(text: str, path) -> str:
    """The leg ("left"/"right") of a data set's side column ("L"/"R")."""
    if text not in _LEG_OF_SIDE:
        raise ValueError(f"{path}: side must be 'L' or 'R', got {text!r}")
    return _LEG_OF_SIDE[text]


def _leg(text: str, path) -> str:
    if text not in LEG_LABEL:
        raise ValueError(f"{path}: side must be 'left' or 'right', got {text!r}")
    return text


def _filtered(key: Key, subjects) -> bool:
    return subjects is None or key[0] in {str(s) for s in subjects}


# ----------------------------------------------------------------------------- IPOL foot IMU
class _Keyed:
    """A record identified by (subject, trial, side)."""

    @property
    def key(self) -> Key:
        return (self.subject, self.trial, self.side)


class _Timed(_Keyed):
    """A keyed record sampled at `time_s`."""

    @property
    def rate_hz(self) -> float:
        return float(1.0 / np.median(np.diff(self.time_s)))


@dataclass(frozen=True)
class ImuTrial(_Timed):
    """One foot IMU stream (Xsens, 100 Hz): acc in m/s^2 and gyro in rad/s, sensor frame, (n, 3)."""

    subject: str
    trial: int
    side: str
    sample: np.ndarray
    time_s: np.ndarray
    acc: np.ndarray
    gyr: np.ndarray


@dataclass(frozen=True)
class AnnotatedSteps(_Keyed):
    """Hand-annotated (toe-off, heel-strike) sample pairs of one foot: each pair is one swing."""

    subject: str
    trial: int
    side: str
    toe_off_sample: np.ndarray
    heel_strike_sample: np.ndarray
    age: float
    height_cm: float
    rate_hz: float = IPOL_RATE_HZ

    @property
    def heel_strike_s(self) -> np.ndarray:
        return self.heel_strike_sample / self.rate_hz

    @property
    def toe_off_s(self) -> np.ndarray:
        return self.toe_off_sample / self.rate_hz


def load_ipol_raw(path, subjects=None) -> dict[Key, ImuTrial]:
    """``ipol_imu_foot_raw.csv.gz`` -> {(subject, trial, side): ImuTrial}, samples sorted."""
    cols = read_table(path)
    names = ("subject", "trial", "side", "sample", "time_s",
             "acc_x", "acc_y", "acc_z", "gyr_x", "gyr_y", "gyr_z")
    _require(cols, path, names)
    num = _numerics(cols, path, names[3:])
    out = {}
    for (subj, trial, side), rows in _groups(cols, path, ("subject", "trial", "side"), "sample"):
        key = (subj, _trial_number(trial, path), _side(side, path))
        if not _filtered(key, subjects):
            continue
        acc = np.stack([num[f"acc_{a}"][rows] for a in "xyz"], axis=1)
        gyr = np.stack([num[f"gyr_{a}"][rows] for a in "xyz"], axis=1)
        out[key] = ImuTrial(subj, key[1], key[2], num["sample"][rows].astype(int),
                            num["time_s"][rows], acc, gyr)
    return out


def load_ipol_events(path, subjects=None) -> dict[Key, AnnotatedSteps]:
    """``ipol_imu_foot_events.csv`` -> {(subject, trial, side): AnnotatedSteps}, pairs sorted."""
    cols = read_table(path)
    names = ("subject", "trial", "side", "toe_off_sample", "heel_strike_sample", "age", "height_cm")
    _require(cols, path, names)
    to = _numeric(cols, path, "toe_off_sample", int)
    hs = _numeric(cols, path, "heel_strike_sample", int)
    age = _numeric(cols, path, "age")
    height = _numeric(cols, path, "height_cm")
    out = {}
    for (subj, trial, side), rows in _groups(cols, path, ("subject", "trial", "side"),
                                             "heel_strike_sample"):
        key = (subj, _trial_number(trial, path), _side(side, path))
        if not _filtered(key, subjects):
            continue
        bad = rows[to[rows] >= hs[rows]]
        if bad.size:
            raise ValueError(f"{path}: row {bad[0] + 2}: toe-off sample {to[bad[0]]} is not "
                             f"before heel-strike sample {hs[bad[0]]}")
        out[key] = AnnotatedSteps(subj, key[1], key[2], to[rows], hs[rows],
                                  float(age[rows[0]]), float(height[rows[0]]))
    return out


# ----------------------------------------------------------------------------- NONAN walks
@dataclass(frozen=True)
class LegRecording(_Timed):
    """One leg of an overground walk (200 Hz): joint angles, segment pitch, contact labels."""

    subject: str
    trial: int
    side: str
    speed_m_s: float
    time_s: np.ndarray
    hip_flexion_rad: np.ndarray
    knee_flexion_rad: np.ndarray
    contact: np.ndarray        # bool, foot on the ground
    heel_strike: np.ndarray    # bool, first sample of each contact
    thigh_pitch_rad: np.ndarray
    shank_pitch_rad: np.ndarray
    foot_pitch_rad: np.ndarray

    @property
    def heel_strike_indices(self) -> np.ndarray:
        return np.flatnonzero(self.heel_strike)

    @property
    def heel_strike_s(self) -> np.ndarray:
        return self.time_s[self.heel_strike]

    def cycles(self) -> list[tuple[int, int]]:
        """Complete heel strike -> heel strike index spans (partial first/last cycles dropped)."""
        return complete_cycles(self.heel_strike_indices)


def load_nonan(path, subjects=None) -> dict[Key, LegRecording]:
    """``nonan_gaitprint_timeseries.csv`` -> {(subject, trial, side): LegRecording}."""
    cols = read_table(path)
    signals = ("hip_flexion_rad", "knee_flexion_rad", "thigh_pitch_rad", "shank_pitch_rad",
               "foot_pitch_rad")
    names = ("subject", "trial", "side", "speed_m_s", "time_s", "contact", "heel_strike") + signals
    _require(cols, path, names)
    num = _numerics(cols, path, names[3:])
    out = {}
    for (subj, trial, side), rows in _groups(cols, path, ("subject", "trial", "side"), "time_s"):
        key = (subj, _trial_number(trial, path), _side(side, path))
        if not _filtered(key, subjects):
            continue
        out[key] = LegRecording(
            subj, key[1], key[2], float(num["speed_m_s"][rows[0]]), num["time_s"][rows],
            *(num[n][rows] for n in signals[:2]),
            num["contact"][rows] > 0.5, num["heel_strike"][rows] > 0.5,
            *(num[n][rows] for n in signals[2:]))
    return out


# ----------------------------------------------------------------------------- phase-averaged
@dataclass(frozen=True)
class PhaseAveragedCycle(_Keyed):
    """One averaged gait cycle of one leg over phase in [0, 1) (phase 0 = heel strike)."""

    subject: str
    group: str
    trial: int
    side: str
    speed_m_s: float           # NaN when the source does not state it
    phase: np.ndarray
    hip_flexion_rad: np.ndarray
    knee_flexion_rad: np.ndarray


def load_gait_signatures(path, subjects=None) -> dict[Key, PhaseAveragedCycle]:
    """``gait_signatures_phaseavg.csv`` (treadmill, able-bodied + stroke, both legs)."""
    cols = read_table(path)
    names = ("subject", "group", "trial", "side", "speed_m_s", "phase", "hip_flexion_rad",
             "knee_flexion_rad")
    _require(cols, path, names)
    num = _numerics(cols, path, names[4:])
    out = {}
    for (subj, trial, side), rows in _groups(cols, path, ("subject", "trial", "side"), "phase"):
        key = (subj, _trial_number(trial, path), _side(side, path))
        if not _filtered(key, subjects):
            continue
        out[key] = PhaseAveragedCycle(subj, str(cols["group"][rows[0]]).strip(), key[1], key[2],
                                      float(num["speed_m_s"][rows[0]]), num["phase"][rows],
                                      num["hip_flexion_rad"][rows], num["knee_flexion_rad"][rows])
    return out


def load_fda_boys(path, subjects=None, side: str = "right") -> dict[Key, PhaseAveragedCycle]:
    """``fda_gait_39boys.csv`` (one leg per boy; the source does not say which, ``side``, "left" or
    "right", labels it)."""
    cols = read_table(path)
    names = ("subject", "trial", "speed_m_s", "phase", "hip_flexion_rad", "knee_flexion_rad")
    _require(cols, path, names)
    num = _numerics(cols, path, names[2:])
    out = {}
    for (subj, trial), rows in _groups(cols, path, ("subject", "trial"), "phase"):
        key = (subj, _trial_number(trial, path), _leg(side, path))
        if not _filtered(key, subjects):
            continue
        out[key] = PhaseAveragedCycle(subj, "children", key[1], key[2],
                                      float(num["speed_m_s"][rows[0]]), num["phase"][rows],
                                      num["hip_flexion_rad"][rows], num["knee_flexion_rad"][rows])
    return out


# ----------------------------------------------------------------------------- helpers
def complete_cycles(heel_strike_indices) -> list[tuple[int, int]]:
    """(start, end) index pairs of complete cycles: start at one strike, end at the next (exclusive).

    Data before the first and after the last strike is a partial cycle and never returned."""
    hs = np.asarray(heel_strike_indices, dtype=int)
    if hs.ndim != 1:
        raise ValueError(f"heel strike indices must be 1-D, got shape {hs.shape}")
    if np.any(np.diff(hs) <= 0):
        raise ValueError("heel strike indices must be strictly increasing")
    return [(int(a), int(b)) for a, b in zip(hs[:-1], hs[1:])]


def estimate_still_offset(signal, rate_hz: float, window_s: float = 1.0) -> np.ndarray:
    """Mean of ``signal`` over its quietest window (lowest summed std), e.g. a gyroscope bias.

    ``signal`` is (n,) or (n, k). Real IMU trials start and end with the wearer standing; the
    quietest window finds that stand without assuming where it is. Returns shape () or (k,)."""
    x = np.asarray(signal, dtype=float)
    flat = x.reshape(len(x), -1)
    w = max(2, int(round(window_s * rate_hz)))
    if len(flat) < w:
        raise ValueError(f"signal of {len(flat)} samples is shorter than the {w}-sample window")
    c1 = np.vstack([np.zeros((1, flat.shape[1])), np.cumsum(flat, axis=0)])
    c2 = np.vstack([np.zeros((1, flat.shape[1])), np.cumsum(flat ** 2, axis=0)])
    mean = (c1[w:] - c1[:-w]) / w
    var = np.maximum((c2[w:] - c2[:-w]) / w - mean ** 2, 0.0)
    best = int(np.argmin(np.sqrt(var).sum(axis=1)))
    return mean[best].reshape(x.shape[1:])


# ----------------------------------------------------------------------------- IPOL quality checks
def ipol_verifiable_steps(trial: ImuTrial, steps: AnnotatedSteps, min_swing_rate: float = 1.0) -> np.ndarray:
    """Mask of the annotated steps the raw stream can confirm.

    A step is verifiable when both its samples lie inside the recording and the foot actually
    rotated during the annotated swing (peak gyroscope norm >= ``min_swing_rate`` rad/s; a real
    swing peaks at several rad/s). Some annotations of the source fall after the end of the
    shipped stream or on a motionless foot: they cannot be detected by any sensor-based method."""
    n = len(trial.time_s)
    norm = np.linalg.norm(trial.gyr, axis=1)
    ok = np.zeros(len(steps.heel_strike_sample), dtype=bool)
    for i, (to, hs) in enumerate(zip(steps.toe_off_sample, steps.heel_strike_sample)):
        ok[i] = 0 <= to and hs < n and norm[to:hs + 1].max() >= min_swing_rate
    return ok


def ipol_time_base_intact(raw: dict, events: dict, key: Key) -> bool:
    """Necessary conditions for an IPOL trial's sample index to still be its time base.

    The source's Xsens streams lost packets (its PacketCounter skips); the shipped CSV numbers the
    remaining rows 0..n-1, so after a loss every later sample is early by the lost time while the
    annotations keep the true timing. The CSV no longer holds the counter, so this checks what is
    left: both feet of the trial (recorded by one synchronised master) have the same number of
    samples, and no annotation of either foot falls beyond its stream. Trials failing it are
    reported separately by the validation; a trial can pass and still contain a loss."""
    subject, trial_no, side = key
    other = (subject, trial_no, "right" if side == "left" else "left")
    if other not in raw or key not in raw:
        return False
    if len(raw[key].time_s) != len(raw[other].time_s):
        return False
    return all(k not in events or events[k].heel_strike_sample.max() < len(raw[k].time_s)
               for k in (key, other))
