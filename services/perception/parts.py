"""Functional parts in perception (pure): a learned part belongs to the whole it lies on.

The network labels a pixel either with a whole-object class (Mug) or with a learned part class
(MugSuppByHook, declared in the model manifest as ``part_of``). A part is part *of* something,
so part pixels are first counted as their whole's class - the mug's mask keeps its handle and
its identity - and each part region is then reported as its own object on the whole it
touches, with an id derived from the whole's (``hanging.ids.part_id``).
"""

from __future__ import annotations

import cv2
import numpy as np

from hanging.ids import part_id

from .tracker import TrackedObject


def split_parts(labels: np.ndarray, classes: tuple[str, ...],
                part_of: dict[str, str]) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Labels with part pixels relabelled to their whole's class, and each part class's mask."""
    if not part_of:
        return labels, {}
    out = labels.copy()
    masks = {}
    kernel = np.ones((3, 3), np.uint8)
    for part, whole in part_of.items():
        if part not in classes or whole not in classes:
            continue
        m = labels == classes.index(part)
        whole_px = cv2.dilate((labels == classes.index(whole)).astype(np.uint8), kernel).astype(bool)
        # Keep only part blobs that touch a whole: a part with no whole in view is noise.
        n, comp = cv2.connectedComponents(m.astype(np.uint8), connectivity=8)
        touching = np.unique(comp[m & whole_px])
        keep = np.isin(comp, touching[touching > 0])
        out[m] = 0
        out[keep] = classes.index(whole)
        masks[part] = keep
    return out, masks


def attach_parts(objects: dict[str, TrackedObject], part_masks: dict[str, np.ndarray],
                 part_of: dict[str, str], min_px: int) -> list[TrackedObject]:
    """One part object per (whole, part class) whose region on the whole has ``min_px`` pixels."""
    out = []
    kernel = np.ones((3, 3), np.uint8)
    for part, mask in part_masks.items():
        whole_class = part_of[part]
        for obj in objects.values():
            if obj.class_name != whole_class:
                continue
            near = cv2.dilate(obj.mask.astype(np.uint8), kernel).astype(bool)
            region = mask & near
            if int(region.sum()) >= min_px:
                out.append(TrackedObject(part_id(obj.object_id, part), part, region))
    return out


def related(a: str, b: str) -> bool:
    """Whether one id is a part of the other (they always touch: never ask about it)."""
    return a.startswith(b + "_") or b.startswith(a + "_")
