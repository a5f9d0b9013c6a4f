"""hexo-eval on closed-loop runs: a run that safe-stopped is refused (no table row, exit 1); in a
run under control the cycles with a held reference or before the drives were enabled are refused
like any unusable cycle; a plain recording is evaluated as before."""
from __future__ import annotations

import json

import pytest

pytest.importorskip("hexo_msgs.msg", reason="hexo_msgs not built/sourced (make build + source tools/env.sh)")

from support import control_bags as cb  # noqa: E402
from hexo_motion.core import promp_io  # noqa: E402
from hexo_motion.offline.cli import eval_main  # noqa: E402
from hexo_motion.offline.evaluate import evaluate_bag, format_report  # noqa: E402


@pytest.fixture(scope="module")
def model_path(tmp_path_factory):
    return promp_io.save(cb.constant_model(), tmp_path_factory.mktemp("model") / "model.json")


def test_a_run_that_safe_stopped_is_refused_instead_of_tabled(tmp_path, model_path, capsys):
    bag = cb.write(cb.Stage(stops=[(2.0, "TRACKING_ERROR")]), tmp_path / "stopped_run")
    assert eval_main(["--model", str(model_path), str(bag), "--no-baseline"]) == 1
    captured = capsys.readouterr()
    out = captured.out
    assert "- stopped_run: this run safe-stopped (1 time: TRACKING_ERROR): no result from it" in out
    assert "| stopped_run |" not in out and "no run walked under control: no table" in out
    assert "not under control" in captured.err
    # the JSON says the same, with the accounting and no legs
    assert eval_main(["--model", str(model_path), str(bag), "--no-baseline", "--json"]) == 1
    doc = json.loads(capsys.readouterr().out)[0]
    assert doc["refused"].startswith("this run safe-stopped") and doc["legs"] == {}
    assert doc["control"]["safe_stops"] == 1 and doc["control"]["interlock_trips"] == 1


def test_in_a_run_under_control_cycles_not_walked_under_control_are_refused(tmp_path, model_path):
    bag = cb.write(cb.Stage(held=[(3.2, 3.4)]), tmp_path / "held_run")
    res = evaluate_bag(promp_io.load(model_path), bag, baseline=False, limits=cb.limits())
    assert "refused" not in res and res["control"]["held"] == 100
    left = res["legs"]["left"]
    reasons = {r["cycle"]: r["reason"] for r in left["rejected"]}
    # left cycles [k-1, k) are numbered from the first strike at 0 s: cycle 1 began before the
    # reset at 0.5 s, cycle 4 [3, 4) holds references
    assert reasons[1] == "not walked under control: before the drives were enabled"
    assert reasons[4] == "not walked under control: reference held (100 samples)"
    assert [c["cycle"] for c in left["cycles"]] == [2, 3, 5, 6, 7, 8]
    text = format_report([res])
    assert "| held_run | L | 6 |" in text
    assert "- held_run: closed-loop run; safe stops 0, interlock trips 0, operator resets 1, held reference " \
           "samples 100 of 4150" in text


def test_a_plain_recording_is_evaluated_as_before(tmp_path, model_path, capsys):
    bag = cb.write(cb.Stage(closed_loop=False), tmp_path / "recording")
    assert eval_main(["--model", str(model_path), str(bag), "--no-baseline"]) == 0
    out = capsys.readouterr().out
    assert "| recording | L | 8 |" in out                     # every cycle, nothing to exclude
    assert "Command path" not in out
