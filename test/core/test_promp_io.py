"""ProMP model files: exact round trip, atomic save, and every broken file refused with a message
that names the file and the problem."""
import json
import os

import numpy as np
import pytest

from hexo_motion.core import promp_io
from hexo_motion.core.promp import ProMP
from hexo_motion.core.promp_io import FORMAT_NAME, FORMAT_VERSION, ModelFileError

JOINTS = ["left_hip", "left_knee", "right_hip", "right_knee"]


@pytest.fixture(scope="module")
def model():
    rng = np.random.default_rng(0)
    z = np.arange(120) / 120
    demos = [np.column_stack([a * np.sin(2 * np.pi * (z + k * 0.25)) for k in range(4)]) + rng.normal(0, 0.01, (120, 4))
             for a in rng.uniform(0.3, 0.6, 8)]
    return ProMP.fit(demos, JOINTS, metadata={"source_bags": ["walk_01.mcap"], "subject": "S1"})


def _write(tmp_path, doc, name="model.json"):
    path = tmp_path / name
    path.write_text(doc if isinstance(doc, str) else json.dumps(doc))
    return path


def test_round_trip_is_exact(model, tmp_path):
    path = promp_io.save(model, tmp_path / "gait.json")
    loaded = promp_io.load(path)
    assert loaded.joint_names == model.joint_names
    assert (loaded.num_basis, loaded.width, loaded.ridge, loaded.num_demos) == \
        (model.num_basis, model.width, model.ridge, model.num_demos)
    np.testing.assert_array_equal(loaded.mean_w, model.mean_w)
    np.testing.assert_array_equal(loaded.cov_w, model.cov_w)
    np.testing.assert_array_equal(loaded.obs_noise, model.obs_noise)
    assert loaded.metadata["source_bags"] == ["walk_01.mcap"]
    assert loaded.metadata["cov_shrinkage"] == model.metadata["cov_shrinkage"]
    z = np.linspace(0, 1, 17, endpoint=False)
    np.testing.assert_array_equal(loaded.mean_trajectory(z), model.mean_trajectory(z))
    w = model.sample(2, rng=1)
    np.testing.assert_allclose(loaded.log_likelihood(w), model.log_likelihood(w), rtol=1e-13)


def test_file_is_readable_and_versioned(model, tmp_path):
    path = promp_io.save(model, tmp_path / "gait.json")
    doc = json.loads(path.read_text())
    assert doc["format"] == FORMAT_NAME and doc["version"] == FORMAT_VERSION == 1
    assert doc["joint_names"] == JOINTS
    assert len(doc["mean_w"]) == 4 and all(len(row) == 10 for row in doc["mean_w"])
    assert len(doc["cov_w"]) == 40 and len(doc["obs_noise_var"]) == 4
    assert path.read_text().count("\n") > 40                    # indented, not one line


def test_save_is_atomic_and_replaces(model, tmp_path):
    path = tmp_path / "gait.json"
    path.write_text("old")
    promp_io.save(model, path)
    assert os.listdir(tmp_path) == ["gait.json"]                # no temporary left behind
    assert promp_io.load(path).num_joints == 4


def test_save_refuses_unserialisable_metadata(model, tmp_path):
    bad = ProMP(model.joint_names, model.num_basis, model.width, mean_w=model.mean_w,
                cov_w=model.cov_w, metadata={"gain": float("nan")})
    with pytest.raises(ValueError, match="not finite"):
        promp_io.save(bad, tmp_path / "x.json")
    assert not list(tmp_path.iterdir())


def _doc(model):
    return promp_io.to_dict(model)


def _broken(model, **changes):
    doc = _doc(model)
    for key, value in changes.items():
        if value is KeyError:
            del doc[key]
        else:
            doc[key] = value
    return doc


@pytest.mark.parametrize("mutate, message", [
    (lambda d: d.update(format="something.else"), "not a ProMP model file: format is 'something.else'"),
    (lambda d: d.update(version=2), "unsupported format version 2 .this software reads version 1"),
    (lambda d: d.pop("cov_w"), "missing field.s. cov_w"),
    (lambda d: d.update(mean_w=[row[:10] for row in d["mean_w"][:3]]), "mean has 30 entries, expected 40 = 4 joints x 10 basis"),
    (lambda d: d.update(mean_w=np.array(d["mean_w"]).reshape(8, 5).tolist()), "mean must be 4 rows .one per joint. of 10 weights"),
    (lambda d: d.update(cov_w=np.eye(30).tolist()), r"covariance has shape \(30, 30\), expected \(40, 40\) = 4 joints x 10 basis"),
    (lambda d: d.update(obs_noise_var=[1e-4] * 3), "observation noise has 3 entries, expected one variance per joint .4."),
    (lambda d: d.update(obs_noise_var=[1e-4, -1e-4, 1e-4, 1e-4]), "observation noise variances must be positive"),
    (lambda d: d["mean_w"][2].__setitem__(3, "x"), "mean contains a non-number 'x'"),
    (lambda d: d["mean_w"][2].pop(), "mean is a ragged list"),
    (lambda d: d.update(num_basis=0), "num_basis must be a positive integer"),
    (lambda d: d.update(width=-1.0), "width must be a finite positive number"),
    (lambda d: d.update(joint_names=["a", "a", "b", "c"]), "joint_names are not unique"),
    (lambda d: d.update(metadata=[1, 2]), "metadata must be a JSON object"),
])
def test_broken_documents_name_the_problem(model, tmp_path, mutate, message):
    doc = _doc(model)
    mutate(doc)
    path = _write(tmp_path, doc)
    with pytest.raises(ModelFileError, match=message) as err:
        promp_io.load(path)
    assert str(path) in str(err.value)
    assert isinstance(err.value, ValueError)


def test_non_positive_definite_covariance_is_refused(model, tmp_path):
    doc = _doc(model)
    cov = np.array(doc["cov_w"])
    vals, vecs = np.linalg.eigh(cov)
    vals[0] = -1e-3                                              # symmetric, one negative eigenvalue
    bad = (vecs * vals) @ vecs.T
    doc["cov_w"] = (0.5 * (bad + bad.T)).tolist()
    with pytest.raises(ModelFileError, match="covariance is not positive definite"):
        promp_io.load(_write(tmp_path, doc))


def test_asymmetric_covariance_is_refused(model, tmp_path):
    doc = _doc(model)
    doc["cov_w"][0][1] += 1e-3
    with pytest.raises(ModelFileError, match="covariance is not symmetric"):
        promp_io.load(_write(tmp_path, doc))


def test_nan_and_infinity_are_refused(model, tmp_path):
    text = json.dumps(_doc(model))
    first = json.dumps(_doc(model)["mean_w"][0][0])
    with pytest.raises(ModelFileError, match="not valid JSON .*NaN"):
        promp_io.load(_write(tmp_path, text.replace(first, "NaN", 1)))
    with pytest.raises(ModelFileError, match="Infinity"):
        promp_io.load(_write(tmp_path, text.replace(first, "-Infinity", 1)))
    doc = _doc(model)
    doc["obs_noise_var"][1] = 1e400                              # json reads overflow as inf
    with pytest.raises(ModelFileError, match="observation noise contains NaN or infinite"):
        promp_io.load(_write(tmp_path, json.dumps(doc).replace("Infinity", "1e400")))


def test_corrupted_and_missing_files(model, tmp_path):
    good = promp_io.save(model, tmp_path / "good.json").read_text()
    truncated = _write(tmp_path, good[: len(good) // 2], "truncated.json")
    with pytest.raises(ModelFileError, match="truncated.json: not valid JSON"):
        promp_io.load(truncated)
    with pytest.raises(ModelFileError, match="expected a JSON object, got list"):
        promp_io.load(_write(tmp_path, "[1, 2]", "list.json"))
    with pytest.raises(ModelFileError, match="absent.json: cannot read"):
        promp_io.load(tmp_path / "absent.json")
    binary = tmp_path / "binary.json"
    binary.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(ModelFileError, match="binary.json"):
        promp_io.load(binary)


def test_numpy_scalars_in_a_model_still_save(tmp_path):
    m = ProMP(["hip"], np.int64(5), np.float64(0.5), num_demos=np.int64(3),
              metadata={"speed": np.float32(1.25), "bags": (tmp_path / "a.mcap",)})
    loaded = promp_io.load(promp_io.save(m, tmp_path / "m.json"))
    assert (loaded.num_basis, loaded.width, loaded.num_demos) == (5, 0.5, 3)
    assert loaded.metadata == {"speed": 1.25, "bags": [str(tmp_path / "a.mcap")]}
