"""Joint limits: bound by name, every field required, errors name the joint and field, the shipped
params file holds a complete set for every joint of the CAN mapping, inside the DBC ranges."""
import pathlib

import pytest
import yaml

from hexo_common.joint_limits import JointLimit, JointLimits, JointLimitsError

REPO = pathlib.Path(__file__).resolve().parents[2]
ENTRY = {"position_min": -0.5, "position_max": 1.2, "velocity_max": 6.0, "acceleration_max": 200.0}


def test_shipped_limits_cover_every_mapped_joint_inside_the_dbc():
    limits = JointLimits.from_params_file(REPO / "config" / "hexo_motion.yaml")
    mapping = yaml.safe_load((REPO / "config" / "can_mapping.yaml").read_text())
    joints = [j["name"] for j in mapping["joints"]]
    assert sorted(limits.names) == sorted(joints)
    import cantools
    db = cantools.database.load_file(str(REPO / "config" / "hexo.dbc"))
    ranges = {}
    for j in mapping["joints"]:
        frame = db.get_message_by_name(j["command"]["frame"])
        p = frame.get_signal_by_name(j["command"]["position"])
        v = frame.get_signal_by_name(j["command"]["velocity"])
        ranges[j["name"]] = (p.minimum, p.maximum, min(abs(v.minimum), abs(v.maximum)))
    limits.require_within(ranges, "DBC range")          # raises if any limit is wider


def test_lookup_is_by_name():
    limits = JointLimits.from_mapping({"left_knee": {**ENTRY, "position_max": 1.6}, "left_hip": ENTRY})
    arr = limits.arrays(["left_hip", "left_knee"])
    assert list(arr["position_max"]) == [1.2, 1.6]
    arr = limits.arrays(["left_knee", "left_hip"])
    assert list(arr["position_max"]) == [1.6, 1.2]


@pytest.mark.parametrize("mapping, message", [
    ({"left_hip": {k: v for k, v in ENTRY.items() if k != "acceleration_max"}}, "left_hip lacks acceleration_max"),
    ({"left_hip": {**ENTRY, "jerk_max": 1.0}}, "unknown keys \\['jerk_max'\\]"),
    ({"left_hip": {**ENTRY, "velocity_max": "fast"}}, "left_hip.velocity_max must be a number"),
    ({"left_hip": {**ENTRY, "velocity_max": True}}, "must be a number"),
    ({"left_hip": {**ENTRY, "position_min": 2.0}}, "position_min 2.0 must be below position_max 1.2"),
    ({"left_hip": {**ENTRY, "acceleration_max": 0.0}}, "acceleration_max must be > 0"),
    ({"left_hip": {**ENTRY, "velocity_max": float("nan")}}, "finite"),
    ({}, "non-empty mapping"),
    ({"left_hip": 3}, "must be a mapping"),
])
def test_bad_limits_name_the_problem(mapping, message):
    with pytest.raises(JointLimitsError, match=message):
        JointLimits.from_mapping(mapping)


def test_missing_joint_and_wider_than_device_are_refused():
    limits = JointLimits([JointLimit("left_hip", **ENTRY)])
    with pytest.raises(JointLimitsError, match="no joint limits for joint 'left_knee'"):
        limits["left_knee"]
    with pytest.raises(JointLimitsError, match="left_hip.position_max 1.2 > DBC 1.0; left_hip.velocity_max 6.0 > DBC 5.0"):
        limits.require_within({"left_hip": (-0.6, 1.0, 5.0)}, "DBC")


def test_params_file_errors(tmp_path):
    with pytest.raises(JointLimitsError, match="cannot read joint limits"):
        JointLimits.from_params_file(tmp_path / "absent.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("gait_phase:\n  ros__parameters: {}\n")
    with pytest.raises(JointLimitsError, match="no '/\\*\\*: ros__parameters: joint_limits:' section"):
        JointLimits.from_params_file(bad)
