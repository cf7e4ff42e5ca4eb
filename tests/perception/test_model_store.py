import json

import numpy as np
import pytest
import torch

from services.perception.model_store import (
    ModelStoreError,
    load_latest,
    load_model,
    save_model,
    version_dir,
    versions,
)
from services.perception.segmentation import SegModel, UNet

CLASSES = ("background", "Floor", "Mug", "Hook")


def small_model(seed: int) -> SegModel:
    torch.manual_seed(seed)
    return SegModel(UNet(len(CLASSES), base=4), CLASSES, (32, 24))


def frame(seed=0):
    rng = np.random.default_rng(seed)
    return rng.integers(0, 255, (24, 32, 3), dtype=np.uint8), rng.uniform(0.5, 2, (24, 32)).astype(np.float32)


def test_round_trip_and_versions(tmp_path):
    m1 = small_model(1)
    man = save_model(tmp_path, m1, train_data_hash="abc", metrics={"val_iou": {"Mug": 0.5}})
    assert man.version == 1 and versions(tmp_path) == [1]
    loaded, man2 = load_model(version_dir(tmp_path, 1))
    assert man2.classes == CLASSES and man2.input_size == (32, 24) and loaded.version == 1
    rgb, depth = frame()
    np.testing.assert_array_equal(m1.predict(rgb, depth), loaded.predict(rgb, depth))
    manifest = json.loads((version_dir(tmp_path, 1) / "manifest.json").read_text())
    assert manifest["train_data_hash"] == "abc" and manifest["metrics"]["val_iou"]["Mug"] == 0.5
    assert save_model(tmp_path, small_model(2), train_data_hash="d", metrics={}).version == 2


def test_truncated_weights_are_refused_and_the_previous_version_is_kept(tmp_path):
    save_model(tmp_path, small_model(1), train_data_hash="a", metrics={})
    save_model(tmp_path, small_model(2), train_data_hash="b", metrics={})
    w = version_dir(tmp_path, 2) / "weights.pt"
    w.write_bytes(w.read_bytes()[: w.stat().st_size // 2])
    with pytest.raises(ModelStoreError, match="truncated"):
        load_model(version_dir(tmp_path, 2))
    model, manifest, skipped = load_latest(tmp_path)
    assert manifest.version == 1 and model.version == 1
    assert len(skipped) == 1 and "seg-v0002" in skipped[0]


def test_corrupt_bytes_and_missing_manifest_are_refused(tmp_path):
    save_model(tmp_path, small_model(1), train_data_hash="a", metrics={})
    save_model(tmp_path, small_model(2), train_data_hash="b", metrics={})
    w = version_dir(tmp_path, 2) / "weights.pt"
    data = bytearray(w.read_bytes())
    data[len(data) // 2] ^= 0xFF  # same size, one byte flipped
    w.write_bytes(bytes(data))
    with pytest.raises(ModelStoreError, match="SHA-256"):
        load_model(version_dir(tmp_path, 2))
    version_dir(tmp_path, 3).mkdir()  # renamed in by hand, never completed
    (tmp_path / ".tmp-seg-v0004-999").mkdir()  # a writer died mid-way: invisible
    _, manifest, skipped = load_latest(tmp_path)
    assert manifest.version == 1 and len(skipped) == 2
    assert "no manifest.json" in skipped[0]


def test_empty_store_gives_a_clear_error(tmp_path):
    with pytest.raises(ModelStoreError, match="no loadable model"):
        load_latest(tmp_path / "nothing")


def test_live_reload_skips_a_half_written_newer_version(tmp_path):
    from services.perception.model_store import load_newer

    save_model(tmp_path, small_model(1), train_data_hash="a", metrics={})
    model, manifest, skipped = load_newer(tmp_path, 0)
    assert manifest.version == 1
    assert load_newer(tmp_path, 1) == (None, None, [])  # nothing newer: keep the current one
    save_model(tmp_path, small_model(2), train_data_hash="b", metrics={})
    (version_dir(tmp_path, 2) / "weights.pt").write_bytes(b"")  # crashed writer
    model, manifest, skipped = load_newer(tmp_path, 1)
    assert model is None and "seg-v0002" in skipped[0]
