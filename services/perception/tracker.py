"""Stable instance ids across frames (mug_1, mug_2, ... ; floor and wall are single ids).

Segments of the same class are matched to existing tracks by an assignment (Hungarian) on a
cost that prefers mask overlap (IoU) and falls back on the distance of 3D world centroids, so
an id survives camera motion (masks shift in the image, centroids do not).

A part view has its own centroid: the tip of a hook seen alone is 10 cm from where the whole
hook's centroid is. So each track also keeps a sample of the object's world points, grown
over the views in which it did not move, and the distance of a segment to a track is the
smaller of the centroid distance and the median distance of the segment's points to the
track's (a piece of something seen before lies on it).

Object permanence: a track only counts as missed in frames where it *should* have been seen
(its centroid projects into the image and nothing nearer hides it; the caller says so with
``visible``). A hook the head turned away from keeps its id for ``max_unseen`` frames and is
recognised where it was when the head turns back; a mug the robot took away is dropped after
``max_missed`` frames of looking at its empty place. Ids are never reused.

Pieces: a segment that finds no track of its own but lies on the kept points of an object
matched in the same frame is another piece of that object (seen either side of something in
front of it): its mask joins that object's, under its id, and its points join the object's.

The kept points are a voxel sample (``memory_voxel_m``, coarsened for large objects to at most
``max_points``): spread evenly over everything seen of the object, so that a table seen one
end at a time is still one table.

Confirmation: a new segment becomes an object (gets an id, is reported) only once it has
been matched in ``min_hits`` frames running; a blob the network mislabels for a frame or two
(a patch of wall read as "mug") never does. Tracks once confirmed are reported at once.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree

from .segmentation import STUFF_CLASSES, Segment

_INFEASIBLE = 1e6


def snake(class_name: str) -> str:
    """``MugSuppByHook`` -> ``mug_supp_by_hook``; ``Mug`` -> ``mug``."""
    return re.sub(r"(?<!^)(?=[A-Z])", "_", class_name).lower()


@dataclass(frozen=True, slots=True)
class TrackerParams:
    min_iou: float = 0.2  # overlap that alone justifies a match
    max_centroid_m: float = 0.08  # centroid distance that justifies a match without overlap
    max_missed: int = 30  # frames a track survives unseen where it should have been seen
    max_unseen: int = 9000  # frames it survives out of view (10 min at 15 Hz)
    # Centroid gate factor for masks cut by the image border: their visible part's centroid
    # is off the object's, by up to half its size.
    border_gate: float = 1.5
    min_hits: int = 1  # frames running a new track must be matched before it gets an id
    max_points: int = 1200  # world points a track keeps of its object
    memory_voxel_m: float = 0.01  # spacing of the kept points (coarser for large objects)
    static_m: float = 0.015  # a view this close to the kept points: the object did not move
    # a second segment with this share of its points within ``piece_m`` of the kept points of
    # an object matched in the same frame is a piece of it (the hook seen either side of a
    # mug on it was two ids, and the agent's verification looked for Support by the other
    # one). A median distance of 1 cm missed pieces 1.1-1.3 cm off (depth noise on a thin
    # hook seen from a new side), which then became hooks of their own
    piece_m: float = 0.02
    piece_share: float = 0.5
    # Objects of these classes are large and seen a part at a time: a table looked at end by
    # end shows parts whose centroids are 30-40 cm apart and that share only a strip. A view
    # of one that continues a track's kept points (5 % of it within ``piece_m`` of them) is
    # that object (or a piece of it), and is remembered with it. By class, not by the size
    # of a view: one wrongly merged view of four hooks on a wall spanned 1.07 m, and a hook
    # track that took it in would go on taking in its neighbours.
    large_classes: tuple[str, ...] = ("Table", "Rack")
    # Kept points of any other object stay within this of where its points were (their
    # median; for a thing that never moves, the median of its first view, fixed: points
    # added on one side move a median along). A view that merged two hooks 30 cm apart (or
    # a hook and a wall patch taken for hook) otherwise grew one hook's points over its
    # neighbour; that hook's views then matched the first track (a kept point at distance 0
    # beats a centroid 1 cm off), and, live, the free hook of the demo scene was never seen
    # under its own id again.
    max_thing_radius_m: float = 0.12
    # Objects of these classes never move (the ontology's Fixed things, less the gripper,
    # which its motors move). Their tracks stay where their points were: a view is theirs if
    # it lies on their kept points (median distance within ``static_gate_m``) or its centroid
    # is near their home (the kept points' median; ``max_centroid_m``), never because it is
    # near the last view's centroid. Live, a hook track matched the gripper (often taken for
    # a hook) as it passed, followed it 30 cm along the wall and took the free hook there as
    # its own: the agent then never saw that hook free.
    static_classes: tuple[str, ...] = ("Hook", "Peg", "Rack", "Table")
    static_gate_m: float = 0.05


@dataclass(slots=True, eq=False)
class Track:
    object_id: str
    class_name: str
    mask: np.ndarray
    centroid: np.ndarray | None  # world metres
    missed: int = 0  # frames unseen where it should have been seen
    unseen: int = 0  # frames unseen, in view or not
    at_border: bool = False  # its last mask touched the image border
    points: np.ndarray | None = None  # (N, 3) world sample of the object, views while still
    hits: int = 1  # frames matched, up to confirmation ("" object_id until then)
    _tree: cKDTree | None = None
    _box: tuple[np.ndarray, np.ndarray] | None = None
    _home: np.ndarray | None = None
    anchor: np.ndarray | None = None  # a fixed thing's first median: its points stay near

    def home(self) -> np.ndarray:
        """The median of the kept points (cached until they change)."""
        if self._home is None:
            self._home = np.median(self.points, axis=0)
        return self._home

    def box(self) -> tuple[np.ndarray, np.ndarray]:
        """The bounding box of the kept points (cached until they change)."""
        if self._box is None:
            self._box = box_of(self.points)
        return self._box

    def _distances(self, pts: np.ndarray, bound: float = np.inf) -> np.ndarray:
        """Distances of ``pts`` to the nearest kept point; ``inf`` beyond ``bound`` (a search
        that may stop there is faster, and every caller only compares with a threshold)."""
        if self._tree is None:
            self._tree = cKDTree(self.points)
        return self._tree.query(pts, k=1, distance_upper_bound=bound)[0]

    def distance_to(self, pts: np.ndarray, q: float = 50.0, bound: float = np.inf) -> float:
        """The ``q``-th percentile of the distances of ``pts`` to the kept points (``inf``
        if beyond ``bound``)."""
        return _percentile(self._distances(pts, bound), q)

    def share_near(self, pts: np.ndarray, near_m: float) -> float:
        """The share of ``pts`` within ``near_m`` of the kept points."""
        return float(np.mean(self._distances(pts, near_m) <= near_m))

    def grow(self, pts: np.ndarray, params: "TrackerParams") -> None:
        """Remember a piece of this object seen beside its whole: all of it, but of a thing
        that never moves only what continues the kept points (within ``piece_m``: a piece
        half on it would otherwise carry the kept points along, frame by frame)."""
        if self.class_name in params.static_classes and self.points is not None:
            pts = pts[self._distances(pts, params.piece_m) <= params.piece_m]
        if len(pts):
            self.remember(pts, params)

    def remember(self, pts: np.ndarray, params: "TrackerParams") -> None:
        """Add ``pts`` to the kept points (a voxel sample of all of them); of a thing (not a
        large class), only those within ``max_thing_radius_m`` of the kept points' median."""
        both = pts if self.points is None else np.concatenate([self.points, pts])
        if self.class_name not in params.large_classes:
            at = np.median(pts if self.points is None else self.points, axis=0)
            if self.class_name in params.static_classes:
                if self.anchor is None or self.points is None:
                    self.anchor = at
                at = self.anchor
            near = np.einsum("ij,ij->i", both - at, both - at) <= params.max_thing_radius_m ** 2
            both = both[near] if near.any() else pts
        kept = voxel_sample(both, params.memory_voxel_m, params.max_points)
        if self.points is not None and np.array_equal(kept, self.points):
            return  # nothing new (a still view, often): the tree and box stay valid
        self.points = kept
        self._tree = self._box = self._home = None


@dataclass(frozen=True, slots=True, eq=False)
class TrackedObject:
    object_id: str
    class_name: str
    mask: np.ndarray


def voxel_sample(pts: np.ndarray, voxel_m: float, most: int) -> np.ndarray:
    """One point per occupied voxel of ``voxel_m`` (the first of each), the voxel grown by
    half until at most ``most`` remain: a sample spread over the whole extent seen, however
    often each side was seen."""
    while True:
        cells = np.floor((pts - pts.min(axis=0)) / voxel_m).astype(np.int64)
        # one integer per cell (a 1-D unique is several times faster than rows)
        key = (cells[:, 0] * (cells[:, 1].max() + 1) + cells[:, 1]) * (cells[:, 2].max() + 1) + cells[:, 2]
        _, first = np.unique(key, return_index=True)
        if len(first) <= most:
            return pts[np.sort(first)]
        voxel_m *= 1.5


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    inter = np.count_nonzero(a & b)
    if inter == 0:
        return 0.0
    return inter / np.count_nonzero(a | b)


def _percentile(d: np.ndarray, q: float) -> float:
    """A percentile that is one of the values (no interpolation: between two ``inf`` of a
    bounded search it would be NaN)."""
    return float(np.percentile(d, q, method="higher"))


def box_of(pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return pts.min(axis=0), pts.max(axis=0)


def _box_gap(a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray]) -> float:
    """Distance between two axis-aligned boxes (lo, hi) of point sets (0 if they meet): a
    lower bound on the distance of any point of one to the other."""
    gap = np.maximum(0.0, np.maximum(a[0] - b[1], b[0] - a[1]))
    return float(np.linalg.norm(gap))


def touches_border(mask: np.ndarray) -> bool:
    return bool(mask[0].any() or mask[-1].any() or mask[:, 0].any() or mask[:, -1].any())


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

    def _cost(self, t: Track, s: Segment, c: np.ndarray | None, pts: np.ndarray | None,
              box: tuple | None) -> float:
        """Identity is where a thing is in the world, not where it is in the picture: the
        camera moves, so image overlap only breaks ties between nearby 3D candidates, and is
        the whole criterion only when depth gives no position."""
        if t.class_name in self.params.static_classes and t.points is not None and pts is not None:
            return self._static_cost(t, s, c, pts, box)
        if t.centroid is not None and c is not None:
            gate = self.params.max_centroid_m
            if t.at_border or touches_border(s.mask):
                gate *= self.params.border_gate
            d = float(np.linalg.norm(t.centroid - c))
            if d > gate and t.points is not None and pts is not None and \
                    _box_gap(t.box(), box) <= gate:  # (else every point is farther: exact)
                d = min(d, t.distance_to(pts, bound=gate))
                if d > gate and self._continues_large(t, pts):
                    d = gate
            if d > gate:
                return _INFEASIBLE  # decided without the (full-frame) mask overlap
            iou = _iou(t.mask, s.mask) if t.unseen == 0 else 0.0
            return d / gate - 0.5 * iou
        iou = _iou(t.mask, s.mask) if t.unseen == 0 else 0.0
        if iou >= self.params.min_iou:
            return 1.0 - iou
        return _INFEASIBLE

    def _static_cost(self, t: Track, s: Segment, c: np.ndarray | None, pts: np.ndarray,
                     box: tuple) -> float:
        """The cost of a view for a track of a class that never moves: how far its points lie
        from the kept points (a large object's view may also continue them), or its centroid
        from the track's home, each in units of its gate."""
        p = self.params
        gate, home_gate = p.static_gate_m, p.max_centroid_m
        if t.at_border or touches_border(s.mask):
            home_gate *= p.border_gate
        cost = np.inf
        if c is not None:
            cost = float(np.linalg.norm(c - t.home())) / home_gate
        if cost > 1.0 and _box_gap(t.box(), box) <= gate:  # (else every point is farther)
            d = t.distance_to(pts, bound=gate)
            if d > gate and self._continues_large(t, pts):
                d = gate
            cost = min(cost, d / gate)
        if cost > 1.0:
            return _INFEASIBLE
        iou = _iou(t.mask, s.mask) if t.unseen == 0 else 0.0
        return cost - 0.5 * iou

    def update(
        self, segments: list[Segment], centroids: list[np.ndarray | None],
        visible: Callable[[np.ndarray], bool] | None = None,
        points: list[np.ndarray | None] | None = None,
    ) -> list[TrackedObject]:
        """Assign ids to this frame's segments (``centroids[i]`` belongs to ``segments[i]``).

        ``visible(world_point)`` says whether a point would be seen in this frame; without
        it (or without a centroid) every unmatched track counts as missed. ``points[i]`` is
        an (N, 3) world sample of segment i (optional)."""
        pts = points if points is not None else [None] * len(segments)
        boxes = [None if p is None or not len(p) else box_of(p) for p in pts]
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
                    [[self._cost(self.tracks[j], segments[i], centroids[i], pts[i], boxes[i])
                      for j in trk_idx]
                     for i in seg_idx]
                )
                rows, cols = linear_sum_assignment(cost)
                pairs = [
                    (seg_idx[r], trk_idx[c])
                    for r, c in zip(rows, cols)
                    if cost[r, c] < _INFEASIBLE
                ]
            paired = {i for i, _ in pairs}
            seg_of = {j: i for i, j in pairs}
            for i, j in pairs:
                self._refresh(j, segments[i], centroids[i], pts[i])
                matched.add(j)
                t = self.tracks[j]
                if not t.object_id:
                    t.hits += 1
                    if t.hits >= self.params.min_hits:
                        t.object_id = self._new_id(cls)
                if t.object_id:
                    out[i] = TrackedObject(t.object_id, cls, segments[i].mask)
            for i in seg_idx:
                if i in paired:
                    continue
                whole = self._whole_of_piece(pts[i], boxes[i], seg_of)
                if whole is not None and out[seg_of[whole]] is not None:
                    # another piece of an object matched in this frame (a hook cut in two by
                    # the mug hanging on it): one object, one id, one mask
                    k = seg_of[whole]
                    out[k] = TrackedObject(out[k].object_id, cls, out[k].mask | segments[i].mask)
                    self.tracks[whole].grow(pts[i], self.params)  # seen while still
                    continue
                confirmed = self.params.min_hits <= 1
                t = Track(self._new_id(cls) if confirmed else "", cls, segments[i].mask,
                          centroids[i])
                if pts[i] is not None and len(pts[i]):
                    t.remember(pts[i], self.params)  # (a thing's first view: within a radius)
                self.tracks.append(t)
                matched.add(len(self.tracks) - 1)
                if confirmed:
                    out[i] = TrackedObject(t.object_id, cls, segments[i].mask)
        for j, t in enumerate(self.tracks):
            if j not in matched:
                t.unseen += 1
                if visible is None or t.centroid is None or visible(t.centroid):
                    t.missed += 1
        p = self.params
        self.tracks = [t for t in self.tracks if t.missed <= p.max_missed and t.unseen <= p.max_unseen
                       and (t.object_id or t.unseen == 0)]  # tentative: matched every frame
        return self._merge_fixed_duplicates([o for o in out if o is not None])

    def _merge_fixed_duplicates(self, out: list[TrackedObject]) -> list[TrackedObject]:
        """Two tracks of a thing that never moves whose kept points lie on each other (half
        of the newer one's within ``piece_m`` of the older one's) are one thing: the newer is
        folded into the older, and this frame's objects speak of the older id. (Live, the
        demo's free hook was seen under three ids - 964, 903 and 484 frames in one run - and
        a mug hung on it touched "hooks" hook_7, hook_16 and hook_17: the agent could not
        tell which held it up and never believed the Support.)"""
        p = self.params
        into: dict[str, str] = {}
        for cls in p.static_classes:
            fixed = [t for t in self.tracks if t.class_name == cls and t.object_id
                     and t.points is not None]
            for k, newer in enumerate(fixed):
                for older in fixed[:k]:
                    if older.object_id in into or _box_gap(older.box(), newer.box()) > p.piece_m:
                        continue
                    if older.share_near(newer.points, p.piece_m) >= p.piece_share:
                        older.grow(newer.points, p)
                        older.missed = min(older.missed, newer.missed)
                        older.unseen = min(older.unseen, newer.unseen)
                        into[newer.object_id] = older.object_id
                        break
        if not into:
            return out
        self.tracks = [t for t in self.tracks if t.object_id not in into]
        merged: dict[str, TrackedObject] = {}
        for o in out:
            oid = into.get(o.object_id, o.object_id)
            if oid in merged:
                merged[oid] = TrackedObject(oid, o.class_name, merged[oid].mask | o.mask)
            else:
                merged[oid] = TrackedObject(oid, o.class_name, o.mask)
        return list(merged.values())

    def _whole_of_piece(self, pts: np.ndarray | None, box: tuple | None,
                        seg_of: dict[int, int]) -> int | None:
        """The track, matched this frame, whose kept points this segment's points lie on
        (``piece_share`` of them within ``piece_m``), if any."""
        if pts is None or not len(pts):
            return None
        best = None
        p = self.params
        for j in seg_of:
            t = self.tracks[j]
            if t.points is None or not t.object_id or _box_gap(t.box(), box) > p.piece_m:
                continue
            share = t.share_near(pts, p.piece_m)
            if self._continues_large(t, pts):
                share = max(share, p.piece_share)
            if share >= p.piece_share and (best is None or share > best[0]):
                best = (share, j)
        return None if best is None else best[1]

    def _continues_large(self, t: Track, pts: np.ndarray, d: np.ndarray | None = None) -> bool:
        """Whether ``pts`` continue a large object's kept points (``d``: their distances to
        them, if known)."""
        p = self.params
        if t.class_name not in p.large_classes:
            return False
        near = _percentile(d, 5.0) if d is not None else t.distance_to(pts, 5.0, p.piece_m)
        return bool(near <= p.piece_m)

    def _refresh(self, j: int, s: Segment, c: np.ndarray | None,
                 pts: np.ndarray | None = None) -> None:
        t = self.tracks[j]
        t.mask = s.mask
        if c is not None:
            t.centroid = c
        if pts is not None and len(pts):
            p = self.params  # (every test below compares with at most this)
            d = t._distances(pts, max(p.static_m, p.piece_m, p.memory_voxel_m)) \
                if t.points is not None else None
            fixed = t.class_name in p.static_classes and t.points is not None
            if fixed and not self._continues_large(t, pts, d):
                # a thing that never moves grows only along what was seen of it: a view 4 cm
                # off that matched would otherwise take the kept points along, step by step
                t.grow(pts[d > p.memory_voxel_m], p)
            elif d is not None and (_percentile(d, 25.0) <= self.params.static_m
                                    or self._continues_large(t, pts, d) or fixed):
                # a quarter of this view lies on what was seen: the same thing, still (or
                # seen from elsewhere); remember all of it that any view showed (what is new
                # of it: a still view adds nothing, and the kept points stay as they are)
                new = pts[d > self.params.memory_voxel_m]
                if len(new):
                    t.remember(new, self.params)
            else:
                t.points, t._tree = None, None  # new, or it moved: what is seen now
                t.remember(pts, self.params)
        t.missed = t.unseen = 0
        t.at_border = touches_border(s.mask)

    def known_ids(self) -> set[str]:
        return {t.object_id for t in self.tracks if t.object_id}
