"""Datasets: hire-sim's generator writes them, `load_dataset` returns NumPy arrays."""

import json

import numpy as np
import pytest

import hire


def test_record_then_load_gives_numpy_episodes(tmp_path):
    counts = hire.record_dataset(tmp_path, "connector", episodes=2, seed=1, recovery_prob=0.0)
    assert set(counts) == {"contact", "acquisition", "insertion", "extraction-return"}
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    eps = hire.load_dataset(tmp_path)
    assert len(eps) == 2
    for ep, row in zip(eps, manifest["episodes"]):
        meta = ep["meta"]
        assert meta["task"] == "connector" and meta["seed"] == row["seed"]
        assert [s["success"] for s in meta["stages"].values()] == row["stages"]
        t, w = ep["wrench_t"], ep["wrench"]
        assert w.shape == (len(t), 6) and w.dtype == np.float64
        np.testing.assert_allclose(np.diff(t), 0.01, atol=1e-9)  # 100 Hz
        r = ep["reasoner"]
        m = len(r["t"])
        np.testing.assert_allclose(np.diff(r["t"]), 0.2, atol=1e-9)  # 5 Hz
        assert r["tcp_pose"].shape == (m, 7) and r["target_pose"].shape == (m, 10, 7)
        assert r["target_gripper"].shape == (m, 10) and len(r["stage"]) == m
        assert set(r["views"]) == {"wrist"}  # the connector task observes the wrist only
        assert r["views"]["wrist"]["images"].shape == (m, 48, 48, 2)
        assert r["views"]["wrist"]["images"].dtype == np.float32
        x = ep["executor"]
        k = len(x["t"])
        assert k > 0 and x["wrench_target"].shape == (k, 6) and x["force_axes"].shape == (k, 6)
        assert x["wrist"].shape[0] == len(x["wrist_index"]) > 0
        assert set(np.unique(x["interval"])) <= set(range(len(ep["intervals"])))
        iv = ep["intervals"][0]
        assert iv["manifold"] == "insertion" and iv["entry_trace"].shape[1] == 7
        assert iv["start"] <= iv["end"]
        # The aliased hover decisions are labelled.
        labels = [d["name"] for d in r["decision"] if d is not None]
        assert "connector.pre-insertion" in labels
        assert np.all((r["decision_label"] >= -1))
    # A fresh recording with the same seed is the same data (deterministic generation).
    again = tmp_path / "again"
    hire.record_dataset(again, "connector", episodes=1, seed=1, recovery_prob=0.0)
    np.testing.assert_array_equal(hire.load_dataset(again)[0]["wrench"], eps[0]["wrench"])


def test_load_errors_name_the_file(tmp_path):
    with pytest.raises(hire.HireError, match="manifest.json"):
        hire.load_dataset(tmp_path / "nothing-here")
