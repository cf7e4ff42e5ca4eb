"""Stable instance ids across frames (mug_1, mug_2, ... ; floor and wall are single ids).

Segments of the same class are matched to existing tracks by an assignment (Hungarian) on a
cost that prefers mask overlap (IoU) and falls back on the distance of 3D world centroids, so
an id survives camera motion (masks shift in the image, centroids do not) and short
occlusions (a track is kept for ``max_missed`` frames). Ids are never reused.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment

from .segmentation import STUFF_CLASSES, Segment

_INFEASIBLE = 1e6


def snake(class_name: str) -> str:
    """``MugSuppByHook`` -> ``mug_supp_by_hook``; ``Mug`` -> ``mug``."""
    return re.sub(r"(?<!^)(?=[A-Z])", "_", class_name).lower()


@dataclass(frozen=True, slots=True)
class TrackerParams:
    min_iou: float = 0.2  # overlap that alone justifies a match
    max_centroid_m: float = 0.08  # centroid distance that justifies a match without overlap
    max_missed: int = 30  # frames a track survives unseen


@dataclass(slots=True, eq=False)
class Track:
    object_id: str
    class_name: str
    mask: np.ndarray
    centroid: np.ndarray | None  # world metres
    missed: int = 0


@dataclass(frozen=True, slots=True, eq=False)
class TrackedObject:
    object_id: str
    class_name: str
    mask: np.ndarray


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    inter = np.count_nonzero(a & b)
    if inter == 0:
        return 0.0
    return inter / np.count_nonzero(a | b)


@dataclass(slots=True)
class Tracker:
    params: TrackerParams = TrackerParams()
    tracks: list[Track] = field(default_factory=list)
    _counters: dict[str, int] = field(default_factory=dict)

    def _new_id(self, class_name: str) -> str:
        base = snake(class_name)
        if class_name in STUFF_CLASSES:
            return base
        n = self._counters.get(base, 0) + 1
        self._counters[base] = n
        return f"{base}_{n}"

    def _cost(self, t: Track, s: Segment, c: np.ndarray | None) -> float:
        """Identity is where a thing is in the world, not where it is in the picture: the
        camera moves, so image overlap only breaks ties between nearby 3D candidates, and is
        the whole criterion only when depth gives no position."""
        if t.centroid is not None and c is not None:
            d = float(np.linalg.norm(t.centroid - c))
            if d > self.params.max_centroid_m:
                return _INFEASIBLE  # decided without the (full-frame) mask overlap
            iou = _iou(t.mask, s.mask) if t.missed == 0 else 0.0
            return d / self.params.max_centroid_m - 0.5 * iou
        iou = _iou(t.mask, s.mask) if t.missed == 0 else 0.0
        if iou >= self.params.min_iou:
            return 1.0 - iou
        return _INFEASIBLE

    def update(
        self, segments: list[Segment], centroids: list[np.ndarray | None]
    ) -> list[TrackedObject]:
        """Assign ids to this frame's segments (``centroids[i]`` belongs to ``segments[i]``)."""
        out: list[TrackedObject | None] = [None] * len(segments)
        matched: set[int] = set()
        for cls in {s.class_name for s in segments} | {t.class_name for t in self.tracks}:
            seg_idx = [i for i, s in enumerate(segments) if s.class_name == cls]
            trk_idx = [j for j, t in enumerate(self.tracks) if t.class_name == cls]
            if cls in STUFF_CLASSES:
                # one region per stuff class: always the same id
                for i in seg_idx:
                    j = trk_idx[0] if trk_idx else None
                    if j is None:
                        self.tracks.append(Track(snake(cls), cls, segments[i].mask, centroids[i]))
                        j = len(self.tracks) - 1
                        trk_idx = [j]
                    self._refresh(j, segments[i], centroids[i])
                    matched.add(j)
                    out[i] = TrackedObject(self.tracks[j].object_id, cls, segments[i].mask)
                continue
            pairs: list[tuple[int, int]] = []
            if seg_idx and trk_idx:
                cost = np.array(
                    [[self._cost(self.tracks[j], segments[i], centroids[i]) for j in trk_idx]
                     for i in seg_idx]
                )
                rows, cols = linear_sum_assignment(cost)
                pairs = [
                    (seg_idx[r], trk_idx[c])
                    for r, c in zip(rows, cols)
                    if cost[r, c] < _INFEASIBLE
                ]
            paired = {i for i, _ in pairs}
            for i, j in pairs:
                self._refresh(j, segments[i], centroids[i])
                matched.add(j)
                out[i] = TrackedObject(self.tracks[j].object_id, cls, segments[i].mask)
            for i in seg_idx:
                if i in paired:
                    continue
                t = Track(self._new_id(cls), cls, segments[i].mask, centroids[i])
                self.tracks.append(t)
                matched.add(len(self.tracks) - 1)
                out[i] = TrackedObject(t.object_id, cls, segments[i].mask)
        for j, t in enumerate(self.tracks):
            if j not in matched:
                t.missed += 1
        self.tracks = [t for t in self.tracks if t.missed <= self.params.max_missed]
        return [o for o in out if o is not None]

    def _refresh(self, j: int, s: Segment, c: np.ndarray | None) -> None:
        t = self.tracks[j]
        t.mask = s.mask
        if c is not None:
            t.centroid = c
        t.missed = 0

    def known_ids(self) -> set[str]:
        return {t.object_id for t in self.tracks}
