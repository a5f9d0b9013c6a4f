"""Bus load of the DBC, recomputed here from frame lengths and cycle times (independent of budget.py)."""
import pathlib
import random

import cantools

from hexo_can_bridge.budget import budget, markdown_table, worst_case_frame_bits
from hexo_can_bridge.protocol import Protocol

CONFIG = pathlib.Path(__file__).resolve().parents[2] / "config"


def _field_bits(dlc):
    """Standard data frame, field by field (ISO 11898-1): (stuffable bits, fixed-form bits)."""
    stuffable = 1 + 11 + 1 + 1 + 1 + 4 + 8 * dlc + 15  # SOF, ID, RTR, IDE, r0, DLC, data, CRC
    fixed = 1 + 1 + 1 + 7 + 3  # CRC delimiter, ACK slot, ACK delimiter, EOF, interframe space
    return stuffable, fixed


def _worst_bits(dlc):
    stuffable, fixed = _field_bits(dlc)
    # one stuff bit after the first 5 equal bits, then after every 4 more (stuff bits start runs)
    max_stuff = 0 if stuffable < 5 else 1 + (stuffable - 5) // 4
    return stuffable + max_stuff + fixed


def _stuffed_length(bits):
    """Length of a bit sequence after CAN bit stuffing (complement inserted after 5 equal bits)."""
    out, run, last = 0, 0, None
    for b in bits:
        out += 1
        run = run + 1 if b == last else 1
        last = b
        if run == 5:
            out += 1  # stuff bit of opposite value starts a new run of length 1
            last, run = 1 - b, 1
    return out


def test_worst_case_bits_match_field_count():
    for dlc in range(9):
        assert worst_case_frame_bits(dlc) == _worst_bits(dlc)
    assert _worst_bits(8) == 135  # the textbook worst case of an 8-byte standard frame


def test_worst_case_bound_holds_for_real_stuffing():
    rng = random.Random(7)
    for dlc in range(9):
        stuffable, fixed = _field_bits(dlc)
        patterns = [[0] * stuffable, [1, 1, 1, 1, 1] + [0, 0, 0, 0, 1, 1, 1, 1] * stuffable]
        patterns += [[rng.randint(0, 1) for _ in range(stuffable)] for _ in range(200)]
        for p in patterns:
            assert _stuffed_length([0] + p[:stuffable - 1]) + fixed <= _worst_bits(dlc)


def test_bus_load_below_80_percent_of_1_mbit():
    db = cantools.database.load_file(str(CONFIG / "hexo.dbc"))
    bits_per_s = sum(_worst_bits(m.length) * 1000.0 / m.cycle_time for m in db.messages)
    load = bits_per_s / 1_000_000
    assert load < 0.80, f"bus load {load:.1%}"
    proto = Protocol.load(CONFIG / "hexo.dbc", CONFIG / "can_mapping.yaml")
    rows, module_load = budget(proto)
    assert abs(module_load - load) < 1e-12
    assert len(rows) == len(db.messages)
    table = markdown_table(proto)
    assert f"{100 * load:.1f}" in table and "HLC_SAFE_STOP" in table
