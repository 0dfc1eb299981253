"""The Python package against the `cmflow` binary on a simulated `tiny` drive.

Needs the binary: `CMFLOW_BIN=/path/to/cmflow` (built from the same checkout); without it the
tests that need a trained run are skipped with that message. Run: `pytest python/tests`.
"""

import json
import os
import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest

import cmflow

BIN = os.environ.get("CMFLOW_BIN")
needs_bin = pytest.mark.skipif(not BIN, reason="set CMFLOW_BIN=/path/to/cmflow to run the tests against the binary")


def run(*args):
    done = subprocess.run([BIN, *map(str, args)], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return done.stdout


def read_safetensors(path):
    """A safetensors file as {name: array}, parsed here (not by cmflow) from its layout: an
    8-byte little-endian header length, a JSON header, then the raw tensors."""
    data = Path(path).read_bytes()
    (n,) = struct.unpack("<Q", data[:8])
    header = json.loads(data[8 : 8 + n])
    body = data[8 + n :]
    dtypes = {"F32": np.float32, "U8": np.uint8}
    out = {}
    for name, t in header.items():
        if name == "__metadata__":
            continue
        start, end = t["data_offsets"]
        out[name] = np.frombuffer(body[start:end], dtype=dtypes[t["dtype"]]).reshape(t["shape"])
    return out


@pytest.fixture(scope="session")
def demo(tmp_path_factory):
    """A simulated tiny drive, its store and a CMFlow run trained for one epoch."""
    root = tmp_path_factory.mktemp("demo")
    run("simulate", "--preset", "tiny", "--seed", 3, "--out", root / "sim")
    run("prepare", "--root", root / "sim", "--out", root / "store")
    run("train", "--store", root / "store", "--out", root / "run", "--size", "small",
        "--supervision", "o,l,c", "--epochs", 1, "--seed", 1)
    return root


@needs_bin
def test_predict_equals_cmflow_infer(demo, tmp_path):
    pair = cmflow.Store(demo / "store").split("test")[0]
    model = cmflow.Model.load(demo / "run")
    assert model.kind == "cmflow"
    out = model.predict(pair["pc1"], pair["pc2"], dt=pair["dt"])
    n = len(pair["pc1"])
    assert out["flow"].shape == (n, 3) and out["flow"].dtype == np.float32
    assert out["static_prob"].shape == (n,) and out["static_mask"].dtype == np.bool_
    assert out["transform"].shape == (4, 4)
    np.save(tmp_path / "a.npy", pair["pc1"])
    np.save(tmp_path / "b.npy", pair["pc2"])
    run("infer", "--checkpoint", demo / "run" / "best.safetensors", "--pc1", tmp_path / "a.npy", "--pc2", tmp_path / "b.npy",
        "--columns", "x,y,z,rcs,v_r", "--dt", pair["dt"], "--out", tmp_path / "inf")
    (written,) = list((tmp_path / "inf" / "pairs").glob("*.safetensors"))
    rust = read_safetensors(written)
    np.testing.assert_allclose(out["flow"], rust["flow"], atol=1e-5)
    np.testing.assert_allclose(out["static_prob"], rust["static_prob"], atol=1e-5)
    np.testing.assert_allclose(out["transform"], rust["radar2_from_radar1"], atol=1e-5)
    assert (out["static_mask"] == (rust["static_mask"] == 1)).all()


@needs_bin
def test_store_samples_equal_the_files(demo):
    store = cmflow.Store(demo / "store")
    assert sorted(store.splits()) == ["test", "train", "val"]
    samples = store.split("val")
    assert samples, "the val split has samples"
    for s in samples[:3]:
        clip, frames = s["id"].split("/")
        raw = read_safetensors(demo / "store" / "val" / clip / f"{frames}.safetensors")
        for key in ("pc1", "pc2", "gt_flow", "gt_static", "gt_class"):
            np.testing.assert_array_equal(s[key], raw[key].reshape(s[key].shape), err_msg=key)
        np.testing.assert_array_equal(s["radar2_from_radar1"].ravel(), raw["radar2_from_radar1"].ravel())


@needs_bin
def test_bad_input_raises_a_clear_python_exception(demo):
    model = cmflow.Model.load(demo / "run")
    good = np.zeros((10, 5), dtype=np.float32)
    good[:, 0] = np.arange(10) + 1.0
    with pytest.raises(ValueError, match=r"pc1: expected shape \(N, 5\)"):
        model.predict(np.zeros((10, 4)), good)
    with pytest.raises(ValueError, match="pc2: non-finite value NaN at row 3"):
        bad = good.copy()
        bad[3, 1] = np.nan
        model.predict(good, bad)
    with pytest.raises(ValueError, match="pc1: not an array of numbers"):
        model.predict([["a", "b", "c", "d", "e"]], good)
    with pytest.raises(ValueError, match="pc1: empty"):
        model.predict(np.zeros((0, 5)), good)
    with pytest.raises(ValueError, match="dt"):
        model.predict(good, good, dt=-1.0)
    with pytest.raises(OSError, match="no-such-run"):
        cmflow.Model.load(demo / "no-such-run")
    with pytest.raises(OSError, match="no split manifest"):
        cmflow.Store(demo / "sim")
    with pytest.raises(ValueError, match="split"):
        cmflow.Store(demo / "store").split("holdout")


def test_metrics_hand_computed():
    pts = np.array([[1.0, 0, 0], [2.0, 0, 0], [3.0, 0, 0], [4.0, 0, 0]])
    gt = np.zeros((4, 3))
    pred = np.zeros((4, 3))
    pred[0] = [0.03, 0, 0]  # within 0.05 m
    pred[1] = [0.2, 0, 0]  # beyond 0.1 m
    m = cmflow.metrics(pts, pred, gt, gt_static=[1, 1, 1, 1])
    assert m["epe"] == pytest.approx((0.03 + 0.2) / 4, abs=1e-6)
    assert m["acc_s"] == pytest.approx(0.75)
    assert m["acc_r"] == pytest.approx(0.75)
    assert m["mrne"] is None
    with pytest.raises(ValueError, match="gt_static"):
        cmflow.metrics(pts, pred, gt, gt_static=[1, 2, 1, 1])


def test_doppler_ego_velocity_recovers_a_known_motion():
    rng = np.random.default_rng(0)
    pts = rng.uniform([2, -20, -1], [50, 20, 2], size=(200, 3))
    v = np.array([8.0, 0.5, 0.0])
    v_r = -(pts / np.linalg.norm(pts, axis=1, keepdims=True)) @ v
    velocity, inliers, sigma = cmflow.doppler_ego_velocity(pts, v_r)
    np.testing.assert_allclose(velocity, v, atol=1e-3)
    assert inliers.all() and sigma < 1e-3
