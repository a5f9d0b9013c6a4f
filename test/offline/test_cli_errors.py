"""Corrupt, truncated, missing and unusable bags: clear errors and nonzero exits from the CLIs."""
import pytest

pytest.importorskip("hexo_msgs.msg", reason="hexo_msgs not built/sourced (make build + source tools/env.sh)")

from support.walks import synthetic_walk  # noqa: E402
from hexo_motion.core import promp_io  # noqa: E402
from hexo_motion.offline import importer  # noqa: E402
from hexo_motion.offline.cli import EXIT_INPUT_ERROR, eval_main, learn_main  # noqa: E402
from hexo_motion.offline.learn import learn_from_bags  # noqa: E402


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    root = tmp_path_factory.mktemp("cli")
    walk = synthetic_walk(strides=5)
    bag = importer.write_walk(walk, root / walk.name, __file__)
    model, _ = learn_from_bags([bag])
    return root, bag, promp_io.save(model, root / "model.json")


def _both(args_learn, args_eval, capsys):
    """Exit codes and stderr of hexo-learn and hexo-eval on the same bad input."""
    out = []
    for fn, args in ((learn_main, args_learn), (eval_main, args_eval)):
        code = fn(args)
        out.append((code, capsys.readouterr().err))
    return out


def test_truncated_bag(good, tmp_path, capsys):
    root, bag, model = good
    cut = tmp_path / "cut"
    cut.mkdir()
    mcap = next(bag.glob("*.mcap"))
    (cut / "cut_0.mcap").write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 2])
    for code, err in _both([str(cut), "-o", str(tmp_path / "m.json")], ["--model", str(model), str(cut)], capsys):
        assert code == EXIT_INPUT_ERROR
        assert "error: truncated bag file" in err and "cut_0.mcap" in err and "at byte" in err
    assert not (tmp_path / "m.json").exists()


def test_corrupt_bag(good, tmp_path, capsys):
    root, bag, model = good
    bad = tmp_path / "bad"
    bad.mkdir()
    data = bytearray(next(bag.glob("*.mcap")).read_bytes())
    mid = len(data) // 2
    data[mid:mid + 64] = bytes(64)               # zeroed bytes inside a compressed chunk
    (bad / "bad_0.mcap").write_bytes(bytes(data))
    for code, err in _both([str(bad), "-o", str(tmp_path / "m.json")], ["--model", str(model), str(bad)], capsys):
        assert code == EXIT_INPUT_ERROR
        assert "bag file" in err and ("corrupt" in err or "truncated" in err)


def test_not_a_bag_and_missing_bag(good, tmp_path, capsys):
    _, _, model = good
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"this is not an mcap file at all")
    for path, what in ((junk, "not_mcap"), (tmp_path / "nowhere", "not_found")):
        for code, err in _both([str(path), "-o", str(tmp_path / "m.json")], ["--model", str(model), str(path)], capsys):
            assert code == EXIT_INPUT_ERROR and what in err


def test_bag_without_joint_states_or_events(tmp_path, capsys):
    walk = synthetic_walk(strides=3)
    walk.positions = None                         # e.g. an IPOL foot-IMU-only walk
    bag = importer.write_walk(walk, tmp_path / "imu_only", __file__)
    assert learn_main([str(bag), "-o", str(tmp_path / "m.json")]) == EXIT_INPUT_ERROR
    assert "no joint states on /hexo/joint_states" in capsys.readouterr().err


def test_bad_model_file(good, tmp_path, capsys):
    _, bag, _ = good
    bad = tmp_path / "m.json"
    bad.write_text('{"format": "something else"}')
    assert eval_main(["--model", str(bad), str(bag)]) == EXIT_INPUT_ERROR
    assert "not a ProMP model file" in capsys.readouterr().err


def test_out_of_range_adapter_option_is_named(good, capsys):
    _root, bag, model = good
    assert eval_main(["--model", str(model), "--target-memory", "1.5", str(bag)]) == EXIT_INPUT_ERROR
    assert "target_memory must be in [0, 1), got 1.5" in capsys.readouterr().err
