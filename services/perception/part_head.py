"""Learned functional parts: a small network that looks at one object at a time.

A part (MugSuppByHook: the part of a mug that a hook holds) is found *inside* an object the
whole-object network has already segmented. The part head sees a square crop around that
object, scaled to ``CROP`` pixels whatever the object's distance, and marks the part's pixels
within the object's mask. Three choices, each measured (part_learning/README.md):

* **Crops, not frames.** A handle is 100-300 pixels of a 320x240 frame; in a crop around its
  mug it is a tenth of the picture. Fine-tuning the frame network's last layers instead found
  the part on 8-27 % of held-out mugs with 5 % of its pixels right; this head finds it on
  most of them.
* **Shape, not colour.** The input is the object's mask and its depth relative to the
  object's median depth: what sticks out of a mug, and where. With RGB as well the head
  learnt the bright side of the mugs it was shown and marked whole sides of other mugs
  (held-out off-hook precision 0.12 with RGB, 0.30 without, at the same detection rate).
* **Its own weights.** The whole-object network is not touched, so the old classes are
  exactly as good as before (the issue's budget is a 0.02 IoU drop; this spends none), and
  a second concept adds a second head instead of retraining the first.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

import cv2
import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

CROP = 64  # side of the square the object is scaled into
PAD = 1.35  # crop side over the object's larger bounding-box side (training jitters it)
DEPTH_RANGE_M = 0.1  # relative depth is fed in units of this, clipped to +-2
ARCH = "partnet-dm-64"  # inputs: relative depth, mask; 64-pixel crops


def _block(cin: int, cout: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, padding=1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True),
        nn.Conv2d(cout, cout, 3, padding=1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


class PartNet(nn.Module):
    """A three-level U-Net on (N, 2, CROP, CROP) crops; one logit per pixel (part or not)."""

    def __init__(self, base: int = 16, in_channels: int = 2):
        super().__init__()
        c = base
        self.base, self.in_channels = base, in_channels
        self.enc1, self.enc2, self.enc3 = _block(in_channels, c), _block(c, 2 * c), _block(2 * c, 4 * c)
        self.mid = _block(4 * c, 4 * c)
        self.up3, self.dec3 = nn.ConvTranspose2d(4 * c, 4 * c, 2, stride=2), _block(8 * c, 2 * c)
        self.up2, self.dec2 = nn.ConvTranspose2d(2 * c, 2 * c, 2, stride=2), _block(4 * c, c)
        self.up1, self.dec1 = nn.ConvTranspose2d(c, c, 2, stride=2), _block(2 * c, c)
        self.head = nn.Conv2d(c, 1, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        e1 = self.enc1(x)
        e2 = self.enc2(F.max_pool2d(e1, 2))
        e3 = self.enc3(F.max_pool2d(e2, 2))
        m = self.mid(F.max_pool2d(e3, 2))
        d3 = self.dec3(torch.cat([self.up3(m), e3], 1))
        d2 = self.dec2(torch.cat([self.up2(d3), e2], 1))
        d1 = self.dec1(torch.cat([self.up1(d2), e1], 1))
        return self.head(d1)[:, 0]


def crop_transform(mask: np.ndarray, pad: float = PAD, shift: tuple[float, float] = (0.0, 0.0),
                   angle_deg: float = 0.0) -> np.ndarray:
    """The 2x3 affine map from frame pixels to a CROP x CROP crop around ``mask``'s bounding
    box (turned by ``angle_deg``, its centre moved by ``shift`` box sides)."""
    x, y, w, h = cv2.boundingRect(mask.astype(np.uint8))
    cx, cy = x + (w - 1) / 2.0, y + (h - 1) / 2.0
    side = float(max(w, h))
    cx, cy = cx + shift[0] * side, cy + shift[1] * side
    m = cv2.getRotationMatrix2D((cx, cy), angle_deg, CROP / (side * pad))
    m[0, 2] += CROP / 2.0 - cx
    m[1, 2] += CROP / 2.0 - cy
    return m


def warp_crop(m: np.ndarray, depth: np.ndarray, planes: list[np.ndarray],
              size: int = CROP) -> tuple[np.ndarray, list[np.ndarray]]:
    """Depth (nearest, edges repeated) and uint8/bool planes (nearest, zero outside) in the
    crop (``size`` pixels square: ``m`` must map onto that size)."""
    d = cv2.warpAffine(depth, m, (size, size), flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE)
    out = [cv2.warpAffine(p.astype(np.uint8), m, (size, size), flags=cv2.INTER_NEAREST, borderValue=0)
           for p in planes]
    return d, out


def crop_input(depth_crop: np.ndarray, mask_crop: np.ndarray, ref_depth: float) -> np.ndarray:
    """(2, CROP, CROP) float32: depth relative to the object's median depth, and its mask."""
    x = np.empty((2, CROP, CROP), np.float32)
    x[0] = np.clip((depth_crop - ref_depth) / DEPTH_RANGE_M, -2.0, 2.0)
    x[1] = mask_crop > 0
    return x


def object_depth(depth: np.ndarray, mask: np.ndarray) -> float:
    vals = depth[mask]
    vals = vals[np.isfinite(vals) & (vals > 0)]
    return float(np.median(vals)) if vals.size else 1.0


def keep_most_probable(found: np.ndarray, prob: np.ndarray, most: int) -> np.ndarray:
    """``found`` kept to its ``most`` pixels of highest ``prob``."""
    n = int(np.count_nonzero(found))
    if n <= most:
        return found
    idx = np.flatnonzero(found)
    keep = idx[np.argpartition(prob.ravel()[idx], n - most)[n - most:]] if most > 0 else idx[:0]
    out = np.zeros_like(found)
    out.ravel()[keep] = True
    return out


@dataclass(slots=True, eq=False)
class PartCandidates:
    """What a head marked on a frame's objects before its share limit: every pixel over its
    threshold (``over``), the probabilities there (``prob``, 0 off the objects), and the
    largest share of a whole the part may take. Perception falls back on them where the
    limited part lost everything in the cut (parts.best_protrusion), and asks for a pixel as
    sure as the head's calibrated threshold (``sure``) where the cut cannot check them."""

    over: np.ndarray  # (H, W) bool
    prob: np.ndarray  # (H, W) float32
    max_share: float
    sure: float


@dataclass(frozen=True, slots=True, eq=False)
class PartHead:
    """One learned part of one whole-object class, and the probability that makes a pixel it."""

    concept: str  # the part's class (e.g. MugSuppByHook)
    whole: str  # the class it is part of (e.g. Mug)
    net: PartNet
    threshold: float = 0.5
    # The largest share of its whole the part may take (1: any). A part is as large as it was
    # seen to be: where the head marks more, its most probable pixels up to this share stay.
    max_share: float = 1.0
    # the threshold it was calibrated at, where ``threshold`` was lowered (0: ``threshold``)
    calibrated: float = 0.0
    _cache: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    @property
    def sure(self) -> float:
        """The probability it was calibrated to call a pixel its part."""
        return self.calibrated or self.threshold

    def find(self, depth: np.ndarray, masks: list[np.ndarray],
             candidates: PartCandidates | None = None) -> list[np.ndarray]:
        """For each object mask (bool, frame-sized), the part's pixels on it (bool);
        ``candidates``, if given, gets what was marked before the share limit."""
        found = []
        for p, mask in zip(self.probabilities(depth, masks), masks):
            over = (p > self.threshold) & mask
            found.append(self.limit(over, p, mask))
            if candidates is not None:
                candidates.over |= over
                np.maximum(candidates.prob, np.where(mask, p, 0.0), out=candidates.prob)
        return found

    def limit(self, found: np.ndarray, prob: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """``found`` (part pixels on ``mask``), kept to the most probable ``max_share`` of it."""
        return keep_most_probable(found, prob, int(self.max_share * np.count_nonzero(mask)))

    def probabilities(self, depth: np.ndarray, masks: list[np.ndarray]) -> list[np.ndarray]:
        """For each object mask, the frame-sized map of part probability (all objects in one
        batch: a few milliseconds for the mugs of a frame)."""
        if not masks:
            return []
        maps, xs, keys = [], [], []
        for mask in masks:
            m = crop_transform(mask)
            d, (mc,) = warp_crop(m, depth, [mask])
            xs.append(crop_input(d, mc, object_depth(depth, mask)))
            maps.append(m)
            key = xs[-1].tobytes() + m.tobytes() + np.int64(depth.shape).tobytes()
            keys.append(hashlib.blake2b(key, digest_size=16).digest())
        # An object that has not moved in a still view gives the very same crop as in the
        # last frame: that frame's map for it is reused (the network is not run again).
        last = self._cache.get("last_maps", {})
        todo = [i for i, k in enumerate(keys) if k not in last]
        if todo:
            with torch.inference_mode():
                # .float(): under the caller's bfloat16 autocast (SegModel.predict) the logits
                # are bfloat16, which numpy has no type for
                x = torch.from_numpy(np.stack([xs[i] for i in todo])).contiguous(
                    memory_format=torch.channels_last)
                probs = torch.sigmoid(self._inference_net()(x).float()).numpy()
        fresh = {keys[i]: self._to_frame(maps[i], p, depth.shape)
                 for i, p in zip(todo, probs if todo else ())}
        out = [fresh[k] if k in fresh else last[k] for k in keys]
        self._cache["last_maps"] = dict(zip(keys, out))
        return out

    @staticmethod
    def _to_frame(m: np.ndarray, p: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
        """The crop's probabilities ``p`` as a frame-sized map (0 off the crop's footprint)."""
        h, w = shape
        corners = np.array([[0, 0, 1], [CROP, 0, 1], [0, CROP, 1], [CROP, CROP, 1]], float).T
        # Back into the frame over the crop's footprint only (the rest stays 0): frame
        # pixel (x0 + u, y0 + v) is crop point m @ (x0 + u, y0 + v, 1).
        foot = cv2.invertAffineTransform(m) @ corners
        x0, y0 = np.clip(np.floor(foot.min(1)).astype(int), 0, [w, h])
        x1, y1 = np.clip(np.ceil(foot.max(1)).astype(int) + 1, 0, [w, h])
        full = np.zeros((h, w), np.float32)
        if x1 > x0 and y1 > y0:
            to_crop = m.copy()
            to_crop[:, 2] += m[:, :2] @ np.array([x0, y0], float)
            full[y0:y1, x0:x1] = cv2.warpAffine(p, to_crop, (int(x1 - x0), int(y1 - y0)),
                                                flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                                borderValue=0.0)
        return full

    def _inference_net(self) -> nn.Module:
        """Batch norms folded into the convolutions (11 -> 7 ms for five mugs, measured), in
        channels_last (oneDNN's faster layout: 0.76 of the time for 1-5 crops on one thread,
        logits within 1e-5; session 37)."""
        fused = self._cache.get("fused")
        if fused is None:
            from .segmentation import fold_batch_norms
            fused = fold_batch_norms(self.net).to(memory_format=torch.channels_last)
            self._cache["fused"] = fused
        return fused
