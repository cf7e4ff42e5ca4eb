"""Where each object was seen, so that a request can name an object that now has a new id (pure).

Perception's track ids are not forever: a table seen from another side shares no surface
with the first view and gets a new id, a hook lost behind the gripper comes back as another.
A goal names the ids it was given; if no recent view shows that id, the solver looks for an
object *of the same class in the same place*: one whose box (the world bounding box of its
points, grown by ``ALIAS_GAP_M``) overlaps the box where the named object was last seen.
Only perception's own masks are used, never the simulation's truth.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from hanging.ids import part_id, whole_of
from hanging.pixels import mask_pixels
from hanging.schema import Frame, MaskSet

from .geometry import back_project

ALIAS_GAP_M = 0.05  # boxes this close are the same place (hooks on a wall are >= 15 cm apart)
SAMPLE_PIXELS = 400  # per mask: enough for a box


@dataclass(frozen=True, slots=True)
class Sighting:
    class_name: str
    lo: np.ndarray  # world box corners (m)
    hi: np.ndarray
    stamp: float


class Sightings:
    def __init__(self, part_class: str) -> None:
        self.part_class = part_class
        self.last: dict[str, Sighting] = {}

    def remember(self, frame: Frame, masks: MaskSet) -> None:
        for m in masks.objects:
            if m.class_name == self.part_class:
                continue
            v, u = mask_pixels(m.mask)
            if len(v) > SAMPLE_PIXELS:
                keep = np.linspace(0, len(v) - 1, SAMPLE_PIXELS).astype(np.int64)
                v, u = v[keep], u[keep]
            sample = np.zeros_like(m.mask)
            sample[v, u] = True
            pts = back_project(frame, sample)
            if len(pts):
                self.last[m.object_id] = Sighting(m.class_name, pts.min(0), pts.max(0), frame.stamp)

    def alias(self, object_id: str, present: set[str]) -> str | None:
        """The id among ``present`` (ids in the views at hand) that is where ``object_id``
        was last seen, of its class; the most recently seen if several; None if none."""
        was = self.last.get(object_id)
        if was is None or object_id in present:
            return None
        near = [(s.stamp, oid) for oid in present if (s := self.last.get(oid)) is not None
                and s.class_name == was.class_name and _boxes_meet(s, was, ALIAS_GAP_M)]
        return max(near)[1] if near else None


def _boxes_meet(a: Sighting, b: Sighting, gap: float) -> bool:
    return bool(np.all(a.lo - gap <= b.hi) and np.all(b.lo - gap <= a.hi))


def renamed(masks: MaskSet, old: str, new: str, part_class: str) -> MaskSet:
    """``masks`` with object ``old`` (and its part) called ``new``."""
    objects = []
    for m in masks.objects:
        if m.object_id == old:
            m = replace(m, object_id=new)
        elif whole_of(m.object_id, part_class) == old:
            m = replace(m, object_id=part_id(new, part_class))
        objects.append(m)
    return replace(masks, objects=tuple(objects))
