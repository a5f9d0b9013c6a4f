"""Mapping YAML validation: every mistake names the offending entry."""
import copy
import pathlib

import cantools
import pytest
import yaml

from hexo_can_bridge.mapping import MappingError, check_against_dbc, load_mapping, parse_mapping
from hexo_can_bridge.protocol import Protocol

CONFIG = pathlib.Path(__file__).resolve().parents[2] / "config"
DOC = yaml.safe_load((CONFIG / "can_mapping.yaml").read_text())
DB = cantools.database.load_file(str(CONFIG / "hexo.dbc"))


def _check(doc):
    check_against_dbc(parse_mapping(doc), DB)


def test_shipped_mapping_is_valid():
    _check(copy.deepcopy(DOC))


@pytest.mark.parametrize("edit, pattern", [
    (lambda d: d["joints"][2]["encoder"].update(frame="JOINT_ENC_XX"), r"joints\[2\]\.encoder\.frame: frame 'JOINT_ENC_XX' is not in the DBC"),
    (lambda d: d["joints"][1]["torque"].update(effort="torq"), r"joints\[1\]\.torque\.effort: signal 'torq' is not in frame JOINT_TRQ_LK"),
    (lambda d: d["joints"][0]["encoder"].pop("velocity"), r"joints\[0\]\.encoder\.velocity: required key missing"),
    (lambda d: d["joints"][0]["encoder"].update(speed="velocity"), r"joints\[0\]\.encoder: unknown key\(s\) \['speed'\]"),
    (lambda d: d["joints"][3].update(name="left_hip"), r"duplicate joint name\(s\) \['left_hip'\]"),
    (lambda d: d["joints"][0]["status"].update(fault="fault_xx"), r"joints\[0\]\.status\.fault: signal 'fault_xx' is not in frame EXO_STATUS"),
    (lambda d: d["imu"]["orientation"].pop("w"), r"imu\.orientation\.w: required key missing"),
    (lambda d: d["wrenches"][1].update(topic=5), r"wrenches\[1\]\.topic: expected str, got 5"),
    (lambda d: d["bus"].update(bitrate=500000), r"bus\.bitrate 500000 disagrees with the DBC Baudrate"),
    (lambda d: d["bus"].update(max_load=1.5), r"bus\.max_load: must be in \(0, 1\]"),
    (lambda d: d.update(schema_version=9), r"schema_version: 9 not supported"),
    (lambda d: d.pop("safe_stop"), r"safe_stop: required key missing"),
    (lambda d: d.update(joints=[]), r"joints: at least one joint"),
])
def test_mistakes_are_reported_with_their_path(edit, pattern):
    doc = copy.deepcopy(DOC)
    edit(doc)
    with pytest.raises(MappingError, match=pattern):
        _check(doc)


def test_file_errors_name_the_file(tmp_path):
    with pytest.raises(MappingError, match="cannot read mapping file"):
        load_mapping(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("joints: [unclosed\n")
    with pytest.raises(MappingError, match="bad.yaml: not valid YAML"):
        load_mapping(bad)
    doc = copy.deepcopy(DOC)
    doc["shoes"]["left"]["frame"] = "SHOE_X"
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump(doc))
    with pytest.raises(MappingError, match=r"m\.yaml: shoes\.left\.frame: frame 'SHOE_X'"):
        Protocol.load(CONFIG / "hexo.dbc", path)
    with pytest.raises(MappingError, match="DBC file not found"):
        Protocol.load(tmp_path / "none.dbc", CONFIG / "can_mapping.yaml")
