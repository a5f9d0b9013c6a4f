"""Leave-one-subject-out runner on synthetic subjects: folds, training sets, 'unlike' flags, table."""
import pytest

pytest.importorskip("hexo_msgs.msg", reason="hexo_msgs not built/sourced (make build + source tools/env.sh)")

from support.walks import synthetic_walk  # noqa: E402
from hexo_motion.core.online_adapter import AdapterConfig  # noqa: E402
from hexo_motion.offline import importer, loso  # noqa: E402
from hexo_motion.offline.segmentation import read_walk  # noqa: E402


@pytest.fixture(scope="module")
def walks(tmp_path_factory):
    root = tmp_path_factory.mktemp("loso")
    out = []
    shapes = {"A": dict(hip_amp=0.34), "B": dict(hip_amp=0.36), "C": dict(hip_amp=0.35),
              "Z": dict(hip_amp=0.2, knee_amp=0.8, knee_offset=0.8)}      # Z: far from the others
    for subj, shape in shapes.items():
        w = synthetic_walk(f"synthetic_{subj}_t1", strides=8, seed=ord(subj), noise=0.004, **shape)
        w.group = "odd" if subj == "Z" else "normal"
        out.append(read_walk(importer.write_walk(w, root / w.name, __file__)))
    return out


def test_every_subject_is_held_out_once_and_the_outlier_is_flagged(walks):
    res = loso.run_loso(walks, AdapterConfig(iterations_per_cycle=3), baseline=False)
    assert list(res["units"]) == ["A", "B", "C", "Z"]
    assert [w["unit"] for w in res["walks"]] == ["A", "B", "C", "Z"]
    for unit, u in res["units"].items():
        assert u["training_units"] == 3                     # the other three, never itself
        s = u["legs"]["left"]["summary"]["promp"]
        assert s["knee"]["after"] < s["knee"]["before"]
    z = res["units"]["Z"]["unlike_training"]
    assert any("odd: 0 of 3 training units" in x for x in z)
    assert any("farther from the mean" in x for x in z)
    assert res["units"]["A"]["unlike_training"] == []
    # Z starts farther from the model than any typical subject
    before = {u: v["legs"]["left"]["summary"]["promp"]["knee"]["before"] for u, v in res["units"].items()}
    assert before["Z"] > 2 * max(before[u] for u in "ABC")
    text = loso.format_loso(res)
    assert "| Z | L | 1 |" in text and "Paper Table 3" in text
    goal = loso.goal_summary(res)
    assert goal["units"] == 4 and 0 <= goal["converged_by_3rd"] <= 4
