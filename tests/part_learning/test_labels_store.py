import os
import signal
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from hanging.schema import CameraIntrinsics
from services.part_learning.labels import geodesic_part
from services.part_learning.store import Exemplar, ExemplarStore

K = CameraIntrinsics(80, 60, 100.0, 100.0, 40.0, 30.0)


def _plane_with_step():
    """A flat surface at 1 m with a second surface 20 cm behind on the right half."""
    depth = np.full((60, 80), 1.0, np.float32)
    depth[:, 40:] = 1.2
    mask = np.ones((60, 80), bool)
    return depth, mask


def test_growth_is_bounded_by_geodesic_radius():
    depth, mask = _plane_with_step()
    contact = np.zeros_like(mask)
    contact[30, 20] = True
    part = geodesic_part(depth, K, mask, contact, radius_m=0.05)
    ys, xs = np.nonzero(part)
    # 0.05 m at 1 m depth and f=100 px is 5 px
    assert part[30, 20] and part[30, 24] and not part[30, 27]
    assert np.hypot(ys - 30, xs - 20).max() <= 5.5


def test_growth_never_crosses_a_depth_discontinuity():
    depth, mask = _plane_with_step()
    contact = np.zeros_like(mask)
    contact[30, 38] = True
    part = geodesic_part(depth, K, mask, contact, radius_m=0.5)
    assert part[:, :40].any() and not part[:, 40:].any()


def test_growth_stays_inside_the_object():
    depth, mask = _plane_with_step()
    mask[:, 25:] = False
    contact = np.zeros_like(mask)
    contact[30, 20] = True
    part = geodesic_part(depth, K, mask, contact, radius_m=1.0)
    assert not part[:, 25:].any() and part[:, :25].all()


def test_no_contact_gives_no_part():
    depth, mask = _plane_with_step()
    assert not geodesic_part(depth, K, mask, np.zeros_like(mask)).any()


def _exemplar(seed=0, concept="MugSuppByHook"):
    rng = np.random.default_rng(seed)
    rgb = rng.integers(0, 255, (60, 80, 3), dtype=np.uint8)
    mask = np.zeros((60, 80), bool)
    mask[10:50, 10:50] = True
    part = np.zeros_like(mask)
    part[10:20, 10:20] = True
    return Exemplar(concept, "mug_1", "hook_1", "support(mug_1,hook_1)", seed, seed / 15,
                    rgb, np.ones((60, 80), np.float32), mask, part, part)


def test_store_round_trip_dedup_and_reopen(tmp_path):
    store = ExemplarStore(tmp_path)
    first = store.add(_exemplar(0))
    assert first is not None
    assert store.add(_exemplar(0)) is None  # the same frame again: skipped
    assert store.add(_exemplar(1)) is not None  # a different image
    assert store.count("MugSuppByHook") == 2
    items = store.list("MugSuppByHook")
    data = store.load(items[0])
    assert data["part_mask"].sum() == 100 and data["rgb"].shape == (60, 80, 3)
    sums = store.checksums()
    store.close()
    again = ExemplarStore(tmp_path)
    assert again.checksums() == sums and again.recovered == 0


def test_a_view_from_where_the_camera_stood_is_a_duplicate(tmp_path):
    """Different pictures of a mug (it rocks on its hook) from one camera pose are one view;
    a camera 5 cm away or turned 5 degrees, or the mug on another hook, gives a new one."""
    from dataclasses import replace
    from hanging.schema import Pose

    def seen_from(seed, pose):
        return replace(_exemplar(seed), camera_pose=pose)

    here = Pose((0.5, 0.2, 1.4), (1.0, 0.0, 0.0, 0.0))
    store = ExemplarStore(tmp_path, same_view_m=0.02, same_view_deg=2.0)
    assert store.add(seen_from(0, here)) is not None
    assert store.add(seen_from(1, here)) is None
    assert store.duplicate("MugSuppByHook", "mug_1", _exemplar(2).rgb, _exemplar(2).object_mask, here,
                           "hook_1")
    assert store.add(seen_from(3, Pose((0.55, 0.2, 1.4), here.orientation))) is not None
    half = np.radians(5.0) / 2  # 5 degrees about z
    turned = Pose(here.position, (float(np.cos(half)), 0.0, 0.0, float(np.sin(half))))
    assert store.add(seen_from(4, turned)) is not None
    # another object from the same place, the mug on another hook, and the hash alone (no
    # thresholds): new views
    assert store.add(replace(seen_from(5, here), object_id="mug_2")) is not None
    assert store.add(replace(seen_from(6, here), supporter_id="hook_2")) is not None
    by_hash = ExemplarStore(tmp_path / "by_hash")
    assert by_hash.add(seen_from(0, here)) is not None and by_hash.add(seen_from(1, here)) is not None


def test_corrupt_exemplar_is_detected(tmp_path):
    store = ExemplarStore(tmp_path)
    store.add(_exemplar(0))
    item = store.list()[0]
    item.path.write_bytes(item.path.read_bytes()[:-20])
    with pytest.raises(OSError, match="corrupt"):
        store.load(item)


def test_writer_killed_mid_write_leaves_no_visible_half_exemplar(tmp_path):
    """SIGKILL a writer process while it is adding exemplars in a loop, then reopen."""
    script = textwrap.dedent(f"""
        import sys, numpy as np
        sys.path.insert(0, {str(tmp_path)!r})
        from services.part_learning.store import Exemplar, ExemplarStore
        s = ExemplarStore({str(tmp_path / 'store')!r}, dedup_bits=-1)
        rng = np.random.default_rng(0)
        mask = np.ones((240, 320), bool)
        i = 0
        print("ready", flush=True)
        while True:
            rgb = rng.integers(0, 255, (240, 320, 3), dtype=np.uint8)
            s.add(Exemplar("C", "o", "h", "s", i, 0.0, rgb, rng.random((240, 320), dtype=np.float32),
                           mask, mask, mask))
            i += 1
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "ready"
    import time
    time.sleep(1.5)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    store = ExemplarStore(tmp_path / "store")
    items = store.list()
    assert items, "the writer stored nothing before it was killed"
    for item in items:  # every visible exemplar is complete and matches its checksum
        assert store.load(item)["rgb"].shape == (240, 320, 3)
    leftovers = [p for p in (tmp_path / "store" / "exemplars").rglob("*") if p.name.endswith(".tmp")]
    assert not leftovers


def test_part_scores_against_the_true_handle():
    from services.part_learning.bench import add_part_score, new_part_score, part_summary
    acc = new_part_score()
    truth = np.zeros((10, 10), bool)
    truth[2:6, 2:6] = True  # 16 px handle
    pred = np.zeros_like(truth)
    pred[2:6, 2:4] = True  # 8 px, all on the handle
    pred[8, 8] = True  # 1 px off it
    add_part_score(acc, pred, truth)
    s = part_summary(acc)
    assert abs(s["precision"] - 8 / 9) < 1e-9 and s["detection_rate"] == 1.0
    assert abs(s["iou"] - 8 / 17) < 1e-9
    assert part_summary(new_part_score())["precision"] is None



def test_handle_labelled_whole_counts_the_handle_pixels_the_model_gives_the_mug():
    from types import SimpleNamespace

    from services.part_learning.bench import _handle_labelled_whole
    labels = np.zeros((10, 10), np.int64)
    labels[2:6, 2:4] = 1  # Mug
    labels[2:6, 4:6] = 2  # Hook
    model = SimpleNamespace(classes=("background", "Mug", "Hook"),
                            predict=lambda rgb, depth, near_view: labels)
    hung = np.zeros((10, 10), bool)
    hung[2:6, 2:6] = True  # half on the mug's label, half on the hook's
    other = np.zeros((10, 10), bool)
    other[2:4, 2:4] = True  # all on the mug's label
    frames = [(SimpleNamespace(rgb=None, depth=None), None)] * 2
    handles = [[(hung, "on_hook")], [(other, "off_hook")]]
    got = _handle_labelled_whole(model, frames, handles, "Mug", (0.0, 1.0, ()))
    assert got == {"on_hook": 0.5, "off_hook": 1.0}
    assert _handle_labelled_whole(model, frames, [[], []], "Mug", (0.0, 1.0, ())) == \
        {"on_hook": None, "off_hook": None}


def _level_camera():
    """A camera at the origin looking along world +x, world z up (image rows go down in z)."""
    from scipy.spatial.transform import Rotation
    from hanging.schema import Pose
    r = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # columns: camera axes
    x, y, z, w = Rotation.from_matrix(r).as_quat()
    return Pose((0.0, 0.0, 0.0), (w, x, y, z))


def test_only_contacts_with_the_supporter_below_bear_the_load():
    from services.part_learning.labels import load_bearing
    depth = np.full((60, 80), 1.0, np.float32)  # 1 px = 1 cm at 1 m
    hook = np.zeros((60, 80), bool)
    hook[30:32, 10:70] = True  # a horizontal bar
    mug = np.zeros((60, 80), bool)
    mug[29, 20:30] = True  # resting on top of the bar: the bar is below
    mug[32, 50:60] = True  # touching it from underneath: the bar is above
    bearing = load_bearing(depth, K, _level_camera(), mug, hook, radius_m=0.015)
    assert bearing[29, 20:30].all()
    assert not bearing[32, 50:60].any()
    assert not load_bearing(depth, K, _level_camera(), mug, np.zeros_like(hook)).any()


def test_a_missed_handle_is_told_where_it_was_lost(tmp_path):
    from services.part_learning.bench import (MISS_CAUSES, miss_cause, miss_tile, new_part_score,
                                              part_summary, write_miss_picture)
    from services.perception.part_head import PartCandidates
    truth = np.zeros((40, 40), bool)
    truth[10:14, 20:24] = True
    mug = np.zeros_like(truth)
    mug[5:30, 5:24] = True

    def marked(prob_on_mug, over):
        prob = np.where(mug, prob_on_mug, 0.0).astype(np.float32)
        return PartCandidates(over & mug, prob, 0.1, 0.5)
    nothing = np.zeros_like(truth)
    assert miss_cause(truth, None) == "not_in_whole"
    # the handle outside the mug's mask: the head never looked there
    outside = marked(0.9, nothing)
    outside.prob[truth] = 0.0
    assert miss_cause(truth, outside) == "not_in_whole"
    assert miss_cause(truth, marked(0.01, nothing)) == "head_under_threshold"
    assert miss_cause(truth, marked(0.01, truth)) == "lost_to_limit_or_cut"
    acc = new_part_score(misses=True)
    acc["misses"]["head_under_threshold"] += 1
    assert part_summary(acc)["misses"] == {c: int(c == "head_under_threshold") for c in MISS_CAUSES}
    assert "misses" not in part_summary(new_part_score())  # the live demo cannot tell
    rgb = np.full((40, 40, 3), 128, np.uint8)
    tile = miss_tile(rgb, mug, truth, marked(0.01, truth), "test")
    assert tile.shape[0] == 96 and tile.shape[2] == 3
    write_miss_picture(str(tmp_path / "m.png"), [tile, tile[:, :50]])
    import cv2
    assert cv2.imread(str(tmp_path / "m.png")).shape == (2 * 98, tile.shape[1], 3)
    write_miss_picture(str(tmp_path / "none.png"), [])
    assert not (tmp_path / "none.png").exists()
