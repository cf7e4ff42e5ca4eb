"""Training crops for a functional part (pure numpy/OpenCV).

The agent sees the part first where it does its job: a handle on a hook, seen in a handful of
hanging episodes. A network fine-tuned on those frames alone learns "the mug pixels next to a
hook" - the context - and finds nothing on a mug standing on a table, whose handle points
sideways. Two augmentations break that shortcut, using only what the agent itself observed:

* **rotation**: an exemplar crop is turned by a random angle, so a handle seen on top of a
  hanging mug is also seen at the side, as on a standing mug (the camera is upright, so plain
  flips would never show this);
* **copy-paste** (after Ghiasi et al., "Simple Copy-Paste", CVPR 2021): the exemplar object
  alone - its pixels, depth and part label, not the hook - is pasted, turned and scaled, into
  frames of other scenes, so the part is seen with no supporter anywhere near it.

Label planes (uint8, ``IGNORE`` = no loss): ``whole`` holds whole-object classes (the part's
pixels count as their whole there), ``part`` holds 1 on part pixels, 0 on pixels of the
object known not to be the part, ``IGNORE`` elsewhere (whether another mug's pixel is a handle,
nobody has shown us).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

IGNORE = 255


@dataclass(frozen=True, slots=True, eq=False)
class Sample:
    """One training image and its two label planes."""

    rgb: np.ndarray  # (H, W, 3) uint8
    depth: np.ndarray  # (H, W) float32 metres
    whole: np.ndarray  # (H, W) uint8 class indices or IGNORE
    part: np.ndarray  # (H, W) uint8 in {0, 1, IGNORE}


def _turn(rgb, depth, planes, angle_deg: float, scale: float, center):
    """Rotate and scale about ``center``; masks and labels by nearest neighbour."""
    h, w = depth.shape
    m = cv2.getRotationMatrix2D((float(center[0]), float(center[1])), angle_deg, scale)
    rgb2 = cv2.warpAffine(rgb, m, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    # An object shown `scale` times larger is that many times closer.
    depth2 = cv2.warpAffine(depth, m, (w, h), flags=cv2.INTER_NEAREST,
                            borderMode=cv2.BORDER_REFLECT) / scale
    planes2 = [cv2.warpAffine(p, m, (w, h), flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT,
                              borderValue=IGNORE) for p in planes]
    return rgb2, depth2.astype(np.float32), planes2


def crop(s: Sample, y0: int, x0: int, size: int) -> Sample:
    sl = np.s_[y0 : y0 + size, x0 : x0 + size]
    return Sample(s.rgb[sl], s.depth[sl], s.whole[sl], s.part[sl])


def rotated_crop(s: Sample, rng: np.random.Generator, size: int, angle_deg: float) -> Sample:
    """A ``size`` crop centred near the exemplar's part, the whole image turned by ``angle_deg``."""
    h, w = s.depth.shape
    ys, xs = np.nonzero(s.part == 1)
    k = int(rng.integers(len(ys))) if len(ys) else 0
    cy, cx = (int(ys[k]), int(xs[k])) if len(ys) else (h // 2, w // 2)
    rgb, depth, (whole, part) = _turn(s.rgb, s.depth, [s.whole, s.part], angle_deg, 1.0, (cx, cy))
    jitter = size // 4
    y0 = int(np.clip(cy - size // 2 + rng.integers(-jitter, jitter + 1), 0, h - size))
    x0 = int(np.clip(cx - size // 2 + rng.integers(-jitter, jitter + 1), 0, w - size))
    return crop(Sample(rgb, depth, whole, part), y0, x0, size)


def paste_object(target: Sample, source: Sample, object_mask: np.ndarray, whole_idx: int,
                 rng: np.random.Generator, angle_deg: float, scale: float) -> Sample:
    """``target`` with ``source``'s object (its pixels only) pasted at a random place.

    The pasted pixels get the whole class and the source's part labels; what they cover in the
    target is hidden behind them, as a real object in front would hide it.
    """
    ys, xs = np.nonzero(object_mask)
    if len(ys) == 0:
        return target
    cy, cx = (ys.min() + ys.max()) / 2.0, (xs.min() + xs.max()) / 2.0
    obj = object_mask.astype(np.uint8)
    rgb, depth, (mask, part) = _turn(source.rgb, source.depth, [obj, source.part], angle_deg,
                                     scale, (cx, cy))
    mask = mask == 1
    ys, xs = np.nonzero(mask)
    if len(ys) == 0:
        return target
    th, tw = target.depth.shape
    oh, ow = ys.max() - ys.min() + 1, xs.max() - xs.min() + 1
    # place the object's box anywhere it fits at least half inside the target
    dy = int(rng.integers(-oh // 2, max(th - oh // 2, 1))) - ys.min()
    dx = int(rng.integers(-ow // 2, max(tw - ow // 2, 1))) - xs.min()
    ty, tx = ys + dy, xs + dx
    inside = (ty >= 0) & (ty < th) & (tx >= 0) & (tx < tw)
    ty, tx, sy, sx = ty[inside], tx[inside], ys[inside], xs[inside]
    out_rgb, out_depth = target.rgb.copy(), target.depth.copy()
    out_whole, out_part = target.whole.copy(), target.part.copy()
    out_rgb[ty, tx] = rgb[sy, sx]
    out_depth[ty, tx] = depth[sy, sx]
    out_whole[ty, tx] = whole_idx
    src_part = part[sy, sx]
    out_part[ty, tx] = np.where(src_part == IGNORE, 0, src_part)  # inside the object: part or not
    return Sample(out_rgb, out_depth, out_whole, out_part)


def photometric(rgb: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Gain, offset and per-channel tint, as in the whole-object training."""
    x = rgb.astype(np.float32) * rng.uniform(0.75, 1.25) + rng.uniform(-20, 20) + rng.normal(0, 6, 3)
    return np.clip(x, 0, 255).astype(np.uint8)
