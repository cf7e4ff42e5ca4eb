"""Per-object 3D velocity from sparse Lucas-Kanade optical flow, in the world frame.

Corners (Shi-Tomasi) are found inside each object's mask in the previous frame, tracked into
the current frame with pyramidal LK, and both ends are back-projected with their own frame's
depth, intrinsics and camera pose. Working in the world frame makes a static object read as
static while the camera moves. Velocity = median world displacement / (stamp difference), so
thresholds are in m/s and do not depend on the frame rate.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from hanging.pixels import mask_pixels
from hanging.schema import CameraIntrinsics, Pose

from .contact import erode
from .geometry import backproject, camera_to_world, evenly


@dataclass(frozen=True, slots=True)
class FlowParams:
    max_corners: int = 40
    quality_level: float = 0.01
    min_distance: int = 3
    block_size: int = 5
    win_size: int = 15
    max_level: int = 2
    min_tracked: int = 3  # fewer tracked points -> velocity unknown
    max_fb_error_px: float = 1.5  # forward-backward consistency check
    land_margin_px: int = 2  # tracked points may land this close outside the current mask
    approach_mps: float = 0.03  # |relative speed along the line| above this is movement
    moves_down_mps: float = 0.03  # world -z speed above this is moving down
    significance: float = 2.0  # ... and this many standard errors of the velocity


@dataclass(frozen=True, slots=True)
class FlowView:
    """What flow needs of one frame."""

    gray: np.ndarray  # (H, W) uint8
    depth: np.ndarray  # (H, W) float32 metres
    intrinsics: CameraIntrinsics
    camera_pose: Pose
    stamp: float
    valid: np.ndarray = field(init=False)  # (H, W) bool: pixels with a depth return

    def __post_init__(self):
        # computed once a frame: every mask's sample and flow seed is cut to it
        object.__setattr__(self, "valid", self.depth > 0)


@dataclass(frozen=True, slots=True)
class ObjectMotion:
    velocity: np.ndarray  # (3,) world m/s
    centroid: np.ndarray  # (3,) world m, current frame
    tracked: int  # points that survived tracking
    # standard error of the velocity (median of the tracked points' velocities), per axis:
    # an untextured mug gives few corners, mostly on its silhouette, whose depth mixes in the
    # background's; a still mug read "moves down" on 7 of 30 frames so (offline, 0.45 m)
    velocity_se: np.ndarray = field(default_factory=lambda: np.zeros(3))


def to_gray(rgb: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)


def _depth_at(depth: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Nearest-pixel depth at sub-pixel points (N, 2) as (u, v); 0 outside the image."""
    h, w = depth.shape
    u = np.rint(pts[:, 0]).astype(np.int64)
    v = np.rint(pts[:, 1]).astype(np.int64)
    inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
    out = np.zeros(len(pts), np.float64)
    out[inside] = depth[v[inside], u[inside]]
    return out


def world_points(pts: np.ndarray, depth: np.ndarray, view: FlowView) -> np.ndarray:
    cam = backproject(pts[:, 0], pts[:, 1], depth, view.intrinsics)
    return camera_to_world(cam, view.camera_pose)


CENTROID_MAX_PIXELS = 2000  # evenly spaced sample of larger masks (a wall has ~50k pixels)


def world_sample(mask: np.ndarray, view: FlowView, most: int = CENTROID_MAX_PIXELS) -> np.ndarray | None:
    """World points of the mask's pixels with depth, ``most`` at most, sampled evenly in
    raster order (so the sample spans the whole mask); None if no pixel has depth."""
    vs, us = mask_pixels(mask & view.valid)
    if len(us) == 0:
        return None
    vs, us = evenly(vs, most), evenly(us, most)
    pts = np.stack([us, vs], axis=1).astype(np.float64)
    return world_points(pts, view.depth[vs, us].astype(np.float64), view)


def centroid(mask: np.ndarray, view: FlowView) -> np.ndarray | None:
    """Median world point of the mask's pixels with depth (robust to a few stray pixels).

    Masks larger than ``CENTROID_MAX_PIXELS`` are sampled evenly in raster order: the median
    moves by well under the tracker's 8 cm gate, and back-projecting a whole wall or floor
    twice per frame cost more than the flow."""
    pts = world_sample(mask, view)
    return None if pts is None else np.median(pts, axis=0)


def _corners(gray: np.ndarray, seed: np.ndarray, params: FlowParams) -> np.ndarray | None:
    """Shi-Tomasi corners inside ``seed``, computed on the mask's bounding box (padded so the
    corner response there is what the whole image would give): a small object costs a small
    window, not a full-frame pass."""
    vs, us = mask_pixels(seed)
    pad = params.block_size + 4  # the Sobel aperture and the block around each pixel
    h, w = gray.shape
    y0, y1 = max(0, vs.min() - pad), min(h, vs.max() + 1 + pad)
    x0, x1 = max(0, us.min() - pad), min(w, us.max() + 1 + pad)
    p = cv2.goodFeaturesToTrack(
        np.ascontiguousarray(gray[y0:y1, x0:x1]),
        maxCorners=params.max_corners,
        qualityLevel=params.quality_level,
        minDistance=params.min_distance,
        blockSize=params.block_size,
        mask=np.ascontiguousarray(seed[y0:y1, x0:x1]).astype(np.uint8),
    )
    if p is None:
        return None
    return p + np.array([x0, y0], np.float32)


def track_points(prev: FlowView, cur: FlowView, prev_mask: np.ndarray, cur_mask: np.ndarray,
                 params: FlowParams = FlowParams()) -> tuple[np.ndarray, ...] | None:
    """The corners of one object tracked from ``prev`` into ``cur`` that pass every check:
    pixel positions (N, 2) in each frame and their depths (N,), or None when fewer than
    ``min_tracked`` do. Also what the demo's report draws as the flow points."""
    # corners away from the mask border: border pixels mix object and background motion
    seed = erode(prev_mask, 1) & prev.valid
    if not seed.any():
        return None
    p0 = _corners(prev.gray, seed, params)
    if p0 is None or len(p0) < params.min_tracked:
        return None
    lk = dict(
        winSize=(params.win_size, params.win_size),
        maxLevel=params.max_level,
        criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 20, 0.03),
    )
    p1, st, _ = cv2.calcOpticalFlowPyrLK(prev.gray, cur.gray, p0, None, **lk)
    back, st_b, _ = cv2.calcOpticalFlowPyrLK(cur.gray, prev.gray, p1, None, **lk)
    p0 = p0.reshape(-1, 2).astype(np.float64)
    p1 = p1.reshape(-1, 2).astype(np.float64)
    fb = np.linalg.norm(back.reshape(-1, 2) - p0, axis=1)
    ok = (st.ravel() == 1) & (st_b.ravel() == 1) & (fb < params.max_fb_error_px)
    # a tracked point must land on the same object in the current frame (grown by
    # land_margin_px: a mask a few pixels short must not throw away good tracks)
    h, w = cur_mask.shape
    u1 = np.clip(np.rint(p1[:, 0]).astype(np.int64), 0, w - 1)
    v1 = np.clip(np.rint(p1[:, 1]).astype(np.int64), 0, h - 1)
    landing = cv2.dilate(cur_mask.astype(np.uint8), np.ones((3, 3), np.uint8),
                         iterations=params.land_margin_px).astype(bool)
    ok &= landing[v1, u1]
    d0 = _depth_at(prev.depth, p0)
    d1 = _depth_at(cur.depth, p1)
    ok &= (d0 > 0) & (d1 > 0)
    if ok.sum() < params.min_tracked:
        return None
    return p0[ok], p1[ok], d0[ok], d1[ok]


def object_motion(
    prev: FlowView,
    cur: FlowView,
    prev_mask: np.ndarray,
    cur_mask: np.ndarray,
    params: FlowParams = FlowParams(),
    cur_centroid: np.ndarray | None = None,
) -> ObjectMotion | None:
    """World velocity of one object between two frames, or None when it cannot be measured.
    ``cur_centroid``: ``centroid(cur_mask, cur)``, if the caller has it already."""
    dt = cur.stamp - prev.stamp
    if dt <= 0:
        return None
    c = centroid(cur_mask, cur) if cur_centroid is None else cur_centroid
    if c is None:
        return None
    tracked = track_points(prev, cur, prev_mask, cur_mask, params)
    if tracked is None:
        return None
    p0, p1, d0, d1 = tracked
    w0 = world_points(p0, d0, prev)
    w1 = world_points(p1, d1, cur)
    v = (w1 - w0) / dt
    velocity = np.median(v, axis=0)
    # robust spread (MAD) -> standard error of a median (1.2533 sigma / sqrt(n))
    sigma = 1.4826 * np.median(np.abs(v - velocity), axis=0)
    se = 1.2533 * sigma / np.sqrt(len(v))
    return ObjectMotion(velocity=velocity, centroid=c, tracked=len(v), velocity_se=se)


def classify_relative(
    s: ObjectMotion, o: ObjectMotion, params: FlowParams = FlowParams()
) -> tuple[str, float]:
    """``approaches`` / ``departs`` / ``stillness`` of s and o, with the signed speed (m/s)
    of o relative to s along the line from s to o (negative = closing)."""
    line = o.centroid - s.centroid
    n = np.linalg.norm(line)
    if n < 1e-9:
        return "stillness", 0.0
    speed = float(np.dot(o.velocity - s.velocity, line / n))
    if speed <= -params.approach_mps:
        return "approaches", speed
    if speed >= params.approach_mps:
        return "departs", speed
    return "stillness", speed


def moves_down(m: ObjectMotion, params: FlowParams = FlowParams()) -> bool:
    """Moving down relative to the floor: world-z velocity below -threshold (z is up), and
    below it by more than ``significance`` standard errors (noise is no motion)."""
    vz, se = float(m.velocity[2]), float(m.velocity_se[2])
    return bool(vz < -params.moves_down_mps and vz < -params.significance * se)


def still(m: ObjectMotion, params: FlowParams = FlowParams()) -> bool:
    """At rest relative to the floor: speed below the movement threshold."""
    return bool(np.linalg.norm(m.velocity) < params.approach_mps)
