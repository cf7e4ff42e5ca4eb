"""The report's picture: RGB | segmentation | flow points | contact masks and parts."""

import cv2
import numpy as np

from hanging.schema import CameraIntrinsics, Frame, MaskSet, ObjectMask, Pose
from services.demo.report import figure, flow_panel

H, W = 120, 160
INTR = CameraIntrinsics(W, H, 150.0, 150.0, W / 2, H / 2)


def _frame(fid: int, shift: int) -> tuple[Frame, MaskSet]:
    """A textured square 1 m away, ``shift`` pixels to the right, before a flat wall."""
    rng = np.random.default_rng(0)
    rgb = np.full((H, W, 3), 90, np.uint8)
    patch = cv2.GaussianBlur(rng.integers(0, 255, (40, 40, 3), dtype=np.uint8), (3, 3), 0)
    rgb[40:80, 50 + shift:90 + shift] = patch
    mask = np.zeros((H, W), bool)
    mask[40:80, 50 + shift:90 + shift] = True
    depth = np.where(mask, 1.0, 1.5).astype(np.float32)
    frame = Frame(fid, fid / 15, "head_cam", rgb, depth, INTR, Pose())
    return frame, MaskSet(fid, frame.stamp, (ObjectMask("mug_1", "Mug", mask),
                                             ObjectMask("wall_1", "Wall", ~mask)))


def test_the_flow_panel_draws_the_tracked_corners_of_objects_not_of_walls():
    before, now = _frame(1, 0), _frame(2, 2)
    panel = flow_panel(*now, before, "MugSuppByHook")
    dimmed = (now[0].rgb * 0.5).astype(np.uint8)
    drawn = np.any(panel != dimmed, axis=2)
    assert drawn[35:85, 45:100].sum() >= 20  # the mug's corners, and their tracks
    assert not drawn[:, 100:].any() and not drawn[:30].any()  # nothing on the wall
    # without a frame before there is nothing to track: the picture only
    assert np.array_equal(flow_panel(*now, None, "MugSuppByHook"), dimmed)


def test_the_figure_has_four_panels_side_by_side():
    before, now = _frame(1, 0), _frame(2, 2)
    assert figure(*now, "MugSuppByHook", before).shape == (H, 4 * W, 3)
