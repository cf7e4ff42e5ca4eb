"""Taskable perception: answers only the queries it was given, per RGB-D frame.

Pure: no bus, no clock. The segmentation model comes in through the constructor (and
``swap_model`` for live reload); time is the frame's own ``stamp``.

Queries (``hanging.schema.Query``):

* ``("contact", s, o)`` -> ``contacts s o`` or ``-contacts s o``; ``o == ""`` asks about
  every other visible object. Contact masks of touching pairs go into the MaskSet.
* ``("relative_movement", s, o)`` -> ``approaches`` / ``departs`` / ``stillness s o``;
  ``o == "floor"`` means movement relative to the floor: ``moves_down s floor`` or its
  negation, and ``stillness s floor`` when it is at rest; ``o == ""`` asks about every other visible object (the floor included).
* ``("objects", c, "")`` -> ``is_a id Class`` for every visible object (of class ``c`` when
  given), with their masks.

No contact seen between two objects that are both cut off by one side of the image, near
each other along it, is no answer (they may touch just out of view), with a note ending in ``NOT_DENIED``.

An id perception has never seen (or has forgotten) gives no triple and a note. With no
queries, ``process`` returns None and runs nothing (not even the network).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Protocol

import cv2
import numpy as np

from hanging.schema import (
    CameraIntrinsics,
    ContactMask,
    Frame,
    MaskSet,
    ObjectMask,
    Query,
    QuerySet,
    RobotDescription,
    Triple,
    TripleBatch,
)

from .config import PerceptionConfig
from .contact import ContactParams, contact_prepared, cut_off_together, has_core, prepare
from .flow import FlowView, ObjectMotion, centroid, classify_relative, moves_down, object_motion, still
from .flow import to_gray, world_sample
from .depth_split import split_at_depth_jumps, without_seen_through
from .fragments import merge_fragments
from .geometry import in_view
from .parts import (attach_parts, best_protrusion, cut_to_protrusion, outline_on_frame_edge,
                    related, split_parts, unlike_neighbours)
from .segmentation import STUFF_CLASSES, LogitsMemo, Segment, instances
from .self_filter import self_mask
from .stuff_patches import reclaim_stuff_patches
from .tracker import TrackedObject, Tracker
from .vertical import NEAR_M, vertical_order

FLOOR = "floor"
NOT_DENIED = "both cut off by the image border; not denied"  # the note of an undecided contact
CUT_NEAR_PX = 8  # ... cut off by one side of the image within this many pixels of each other
PREDICATES = ("contact", "relative_movement", "objects")
TRACK_SAMPLE = 150  # world points per segment for the tracker


class Segmenter(Protocol):
    """What perception needs of a model (``segmentation.SegModel`` is one)."""

    classes: tuple[str, ...]
    version: int

    def predict(self, rgb: np.ndarray, depth: np.ndarray,
                min_confidence: dict[str, float] | None = None,
                reclaim: tuple[tuple[str, str, float], ...] = (),
                part_reclaim: tuple[tuple[str, str, float], ...] = (),
                known: dict[str, np.ndarray] | None = None,
                near_view: tuple[float, float, tuple[str, ...]] = (0.0, 1.0, ()),
                searched_out: dict[str, np.ndarray] | None = None,
                memo: LogitsMemo | None = None,
                candidates_out: dict | None = None) -> np.ndarray: ...


class FrameError(ValueError):
    """A frame perception cannot use; ``kind`` is a short counter name for the node."""

    def __init__(self, kind: str, message: str):
        super().__init__(message)
        self.kind = kind


def validate_frame(frame: Frame) -> None:
    rgb, depth = frame.rgb, frame.depth
    if depth is None or not isinstance(depth, np.ndarray) or depth.size == 0:
        raise FrameError("missing_depth", f"frame {frame.frame_id}: no depth image")
    if not isinstance(rgb, np.ndarray) or rgb.ndim != 3 or rgb.shape[2] != 3:
        shape = getattr(rgb, "shape", None)
        raise FrameError("shape", f"frame {frame.frame_id}: rgb shape {shape}, expected (H, W, 3)")
    if rgb.dtype != np.uint8:
        raise FrameError("dtype", f"frame {frame.frame_id}: rgb dtype {rgb.dtype}, expected uint8")
    if depth.ndim != 2 or depth.shape != rgb.shape[:2]:
        raise FrameError(
            "shape", f"frame {frame.frame_id}: depth shape {depth.shape}, rgb {rgb.shape[:2]}"
        )
    if depth.dtype != np.float32:
        raise FrameError(
            "dtype", f"frame {frame.frame_id}: depth dtype {depth.dtype}, expected float32"
        )
    if not np.isfinite(depth).all() or (depth < 0).any():
        raise FrameError("depth_values", f"frame {frame.frame_id}: depth has NaN/inf/negative")
    k = frame.intrinsics
    if (k.width, k.height) != (rgb.shape[1], rgb.shape[0]) or k.fx <= 0 or k.fy <= 0:
        raise FrameError(
            "intrinsics",
            f"frame {frame.frame_id}: intrinsics {k.width}x{k.height} f=({k.fx}, {k.fy})"
            f" do not fit an image of {rgb.shape[1]}x{rgb.shape[0]}",
        )
    if float(np.linalg.norm(frame.camera_pose.orientation)) < 1e-6:
        raise FrameError("pose", f"frame {frame.frame_id}: camera orientation has zero norm")


def changed_pixels(a: Frame, b: Frame, depth_m: float, rgb_levels: int) -> np.ndarray | None:
    """Where ``b``'s picture differs from ``a``'s (bool, H x W): depth changed by more than
    ``depth_m`` or a colour by more than ``rgb_levels``; None if the camera moved (or the
    frames differ in size): then everything may have."""
    if a.rgb.shape != b.rgb.shape or a.camera_pose != b.camera_pose:
        return None
    # OpenCV's absdiff and max: a tenth of numpy's time (1.5 ms a frame on the bench)
    da, db = np.ascontiguousarray(a.depth), np.ascontiguousarray(b.depth)
    with np.errstate(invalid="ignore"):  # inf / nan depth (nothing there) compares unequal
        moved = ~(cv2.absdiff(da, db) <= depth_m)
    moved &= ~(np.isinf(da) & (da == db))  # sky stays sky
    d = cv2.absdiff(np.ascontiguousarray(a.rgb), np.ascontiguousarray(b.rgb))
    moved |= cv2.max(cv2.max(d[..., 0], d[..., 1]), d[..., 2]) > rgb_levels
    return moved


def mask_box(mask: np.ndarray) -> tuple[int, int, int, int] | None:
    """(y0, y1, x0, x1): the bounding box of the True pixels of ``mask`` (None: there are none)."""
    rows, cols = np.flatnonzero(mask.any(1)), np.flatnonzero(mask.any(0))
    return None if len(rows) == 0 else (int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1)


@dataclass(slots=True, eq=False)
class _Seen:
    """One processed frame: its flow view and its tracked objects by id."""

    frame_id: int
    view: FlowView
    objects: dict[str, TrackedObject]


class Perception:
    def __init__(self, model: Segmenter, config: PerceptionConfig = PerceptionConfig(),
                 robot: RobotDescription | None = None):
        self.config = config
        self.model = self._part_thresholds(model)
        self.queries = QuerySet(iteration=0)
        self.tracker = Tracker(config.tracker_params())
        self._contact_params = config.contact_params()
        self._contact_params_seen = replace(self._contact_params, occluded_gap_m=0.0)
        self._keep_params = config.contact_keep_params()
        self._keep_params_seen = replace(self._keep_params, occluded_gap_m=0.0)
        self._touching: dict[frozenset, float] = {}  # pair of ids -> stamp last seen touching
        self._confidence = config.confidence_floors()
        self._reclaim = config.reclaim_rules()
        self._part_reclaim = config.part_reclaim_rules()
        self._near_view = config.near_view()
        self._flow_params = config.flow_params()
        self._last_frame: Frame | None = None  # kept by reference only; segmented on demand
        self._prev: _Seen | None = None
        self._body_axes: dict = {}  # object id -> parts.BodyAxis, while it is in view
        # the segmented frame the last parts were refined on, and per whole (id) the region,
        # the whole's mask and the refined part: a frame that reuses those segments and shows
        # the same two masks reuses the part, as contacts are reused (_contact_memo)
        self._refined: tuple[Frame | None, dict[str, tuple]] = (None, {})
        # the last frame the network ran on, and its segments (pieces, split and joined) and
        # part masks: reused for frames that show the same (config unchanged_max_px)
        self._segmented: tuple[Frame, list, dict] | None = None
        # ... and its network logits: a frame from the same camera pose runs the network only
        # where its picture changed (config region_max_share; segmentation.LogitsMemo)
        self._logits_memo = LogitsMemo()
        # the network's class map of the last segmented picture, and the frame (id) it was
        # last used for: what the benchmark scores
        self.last_labels: np.ndarray | None = None
        self.labels_of: int | None = None
        self.network_runs = {"whole": 0, "region": 0}  # network runs on a whole frame / a region
        # ... and, if it was a near view, the wholes its part heads looked in (class -> mask)
        self._part_search: dict[str, np.ndarray] = {}
        # each part class -> what its head marked before its share limit, on the frame the
        # network last ran on (part_head.PartCandidates; parts.best_protrusion)
        self._part_candidates: dict = {}
        self._samples: tuple | None = None  # (segmented frame, its pieces' world samples, centroids)
        # the last frame's contact answers, for frames that reuse the same segments: pair ->
        # (first id, ContactResult, the two masks it was computed on, vertical_order answers
        # by ordered pair); the same picture with the same masks gives the same answer
        self._contact_memo: dict[frozenset, tuple] = {}
        self._contact_memo_from: Frame | None = None  # the segmented frame they were made on
        self._reuse_contacts = False  # whether the last frame seen reused its segments
        # where the last frame the network ran on changed since the frame segmented before it,
        # from the same camera pose: (that frame, changed pixels); None if the camera moved.
        # A pair whose masks are the same, and where no pixel changed, where its contact reads
        # them (contact_window) keeps its answer (_Answer._contact)
        self._changed: tuple[Frame, np.ndarray] | None = None
        self.contacts_reused = 0  # pairs answered from _contact_memo
        self.labels_reused = 0  # frames answered with the pieces of the last network run (unchanged)
        self.stage_s: dict[str, float] = {}  # last frame's time per stage (bench/status)
        self.gripper_size: tuple[float, float, float] | None = None  # set_robot (self filter)
        if robot is not None:
            self.set_robot(robot)

    # -- control ---------------------------------------------------------------------------

    def set_queries(self, qs: QuerySet) -> None:
        """Replace the whole query set (the reasoner sends one per iteration)."""
        for q in qs.queries:
            if q.predicate not in PREDICATES:
                raise ValueError(f"unknown query predicate {q.predicate!r}; known: {PREDICATES}")
        self.queries = qs

    def set_robot(self, robot: RobotDescription) -> None:
        """The robot's own shape, for the self filter (self_filter.py)."""
        self.gripper_size = robot.gripper_size

    def swap_model(self, model: Segmenter) -> None:
        """Use a new model from the next frame on. Ids of the current tracks are kept."""
        self.model = self._part_thresholds(model)
        self._segmented = None
        self._logits_memo = LogitsMemo()
        self._contact_memo = {}

    def _part_thresholds(self, model: Segmenter) -> Segmenter:
        """``model`` with its part heads' thresholds at most config ``part_threshold_max``."""
        lower = getattr(model, "with_part_thresholds_at_most", None)
        return model if lower is None else lower(self.config.part_threshold_max)

    # -- per frame -------------------------------------------------------------------------

    def process(self, frame: Frame) -> tuple[TripleBatch, MaskSet] | None:
        validate_frame(frame)
        self.stage_s = {}
        if frame.camera != self.config.camera:
            raise FrameError("camera", f"frame from {frame.camera!r}, serving {self.config.camera!r}")
        last, self._last_frame = self._last_frame, frame
        if not self.queries.queries:
            return None
        t0 = time.perf_counter()
        # flow needs the previous frame segmented too; segment it now if nobody asked then
        if last is None or not self._recent(last, frame):
            self._prev = None
        elif self._prev is None or self._prev.frame_id != last.frame_id:
            self._prev = self._see(last)
        cur = self._see(frame)
        answer = _Answer(frame, cur, self)
        for q in self.queries.queries:
            answer.add(q)
        self._prev = cur
        self.stage_s["total"] = time.perf_counter() - t0
        return answer.result(self.queries.iteration, self.stage_s)

    def see_all(self, frame: Frame) -> MaskSet:
        """Every object (and learned part) segmented in ``frame``, unasked: for benchmarks and
        offline tools that need the masks the service would give. The service itself
        publishes only what the reasoner queries (``process``)."""
        validate_frame(frame)
        cur = self._see(frame)
        objs = tuple(ObjectMask(o.object_id, o.class_name, o.mask) for o in cur.objects.values())
        return MaskSet(frame.frame_id, frame.stamp, objs)

    def _recent(self, a: Frame, b: Frame) -> bool:
        """Whether ``a`` can serve as the previous frame for optical flow into ``b``: close in
        time, and the camera did not jump (features cannot be tracked across a jump, and a
        guess would read as everything moving)."""
        if not 0 < b.stamp - a.stamp <= self.config.max_frame_gap_s:
            return False
        moved = np.linalg.norm(np.subtract(a.camera_pose.position, b.camera_pose.position))
        turned = 2 * np.degrees(np.arccos(min(1.0, abs(float(np.dot(a.camera_pose.orientation,
                                                                       b.camera_pose.orientation))))))
        return moved <= self.config.max_camera_jump_m and turned <= self.config.max_camera_turn_deg

    def _segments(self, frame: Frame) -> tuple[list, dict, float | None]:
        """The objects' pieces in ``frame`` (network labels, then split at depth jumps and
        joined across gaps), the learned parts' masks, and the seconds the network took (None:
        it did not run); the
        pieces and parts of the last frame the network ran on if nothing in view changed since
        (config ``unchanged_max_px``)."""
        cfg = self.config
        last = self._segmented
        moved = None if last is None else \
            changed_pixels(last[0], frame, cfg.unchanged_depth_m, cfg.unchanged_rgb)
        n_moved = -1 if moved is None else np.count_nonzero(moved)
        if 0 <= n_moved <= cfg.unchanged_max_px:
            self.labels_reused += 1
            self.labels_of = frame.frame_id
            self._reuse_contacts = True
            # copies: what is built on them (tracks, parts) may change masks in place
            return ([replace(g, mask=g.mask.copy()) for g in last[1]],
                    {k: m.copy() for k, m in last[2].items()}, None)
        self._reuse_contacts = False
        self._changed = None if moved is None else (last[0], moved)
        t0 = time.perf_counter()
        searched: dict[str, np.ndarray] = {}
        candidates: dict = {}
        memo = self._logits_memo
        memo.region, regions_before = None, memo.regions_run
        if n_moved > 0 and cfg.region_max_share > 0 and memo.source is last[0]:
            box = mask_box(moved)  # (some pixel changed)
            if (box[1] - box[0]) * (box[3] - box[2]) <= cfg.region_max_share * moved.size:
                memo.region = box
        memo.source = None  # until this frame's run has finished
        split = self._split_pieces(frame)
        labels = self.model.predict(frame.rgb, frame.depth, self._confidence, self._reclaim,
                                    self._part_reclaim, self.known_pixels(frame), self._near_view,
                                    searched, memo=memo, candidates_out=candidates,
                                    part_wholes=split if cfg.part_wholes_split else None)
        self.last_labels, self.labels_of, memo.source = labels, frame.frame_id, frame
        self.network_runs["region" if memo.regions_run > regions_before else "whole"] += 1
        self._part_search = searched
        self._part_candidates = candidates
        network_s = time.perf_counter() - t0
        classes = tuple(self.model.classes)
        part_of = dict(getattr(self.model, "part_of", ()))
        labels, part_masks = split_parts(labels, classes, part_of)
        segs = instances(labels, classes, cfg.min_segment_px)
        segs = split(segs)
        segs = merge_fragments(segs, frame.depth, frame.intrinsics, cfg.merge_classes,
                               cfg.merge_gap_m, cfg.merge_bridge_m)
        segs = [g for g in segs if g.area >= cfg.min_object_px
                and (g.class_name not in cfg.solid_classes or has_core(g.mask))]
        segs = reclaim_stuff_patches(segs, frame.depth, frame.intrinsics, cfg.stuff_patch_classes,
                                     cfg.stuff_patch_m, cfg.stuff_patch_share,
                                     cfg.stuff_patch_off_m, cfg.stuff_patch_off_share)
        self._segmented = (frame, [replace(g, mask=g.mask.copy()) for g in segs],
                           {k: m.copy() for k, m in part_masks.items()})
        return segs, part_masks, network_s

    def _split_pieces(self, frame: Frame):
        """Pieces of the network's labels -> the objects perception makes of them: split at
        depth jumps (depth_split.py). A piece split once in this frame (for the part heads) is
        not split again for the objects: its results come back as copies."""
        cfg = self.config
        done: dict[tuple[str, bytes], list[Segment]] = {}

        def split(segs: list[Segment]) -> list[Segment]:
            out = []
            for seg in segs:
                key = (seg.class_name, np.packbits(seg.mask).tobytes())
                if key in done:
                    out.extend(replace(g, mask=g.mask.copy()) for g in done[key])
                    continue
                pieces = split_at_depth_jumps(
                    [seg], frame.depth, frame.intrinsics, cfg.split_classes, cfg.split_jump_m,
                    cfg.split_rejoin_m, cfg.min_segment_px, cfg.split_object_px,
                    cfg.split_drop_m, cfg.split_crumb_drop_m)
                done[key] = pieces
                out.extend(pieces)
            return out
        return split

    def part_candidates(self, concept: str):
        """What ``concept``'s part head marked before its share limit on the frame the network
        last ran on (``labels_of``): ``part_head.PartCandidates``, None without such a head.
        For benchmarks: where a part was lost (part_learning/bench.py)."""
        return self._part_candidates.get(concept)

    def known_pixels(self, frame: Frame) -> dict[str, np.ndarray] | None:
        """Pixels whose class perception knows without the network: the robot's gripper,
        where the frame says it was (config ``self_filter_margin_m``; 0: off)."""
        if (self.config.self_filter_margin_m <= 0 or frame.gripper_pose is None
                or self.gripper_size is None):
            return None
        return {"Gripper": self_mask(frame.depth, frame.intrinsics, frame.camera_pose,
                                     frame.gripper_pose, self.gripper_size,
                                     self.config.self_filter_margin_m)}

    def _see(self, frame: Frame) -> _Seen:
        t_start = time.perf_counter()
        segs, part_masks, network_s = self._segments(frame)
        view = FlowView(
            to_gray(frame.rgb), frame.depth, frame.intrinsics, frame.camera_pose, frame.stamp
        )
        part_of = dict(getattr(self.model, "part_of", ()))
        seg_frame = self._segmented[0] if self._segmented is not None else None
        if network_s is None and self._samples is not None and self._samples[0] is seg_frame:
            pts, cents = self._samples[1:]  # the same pieces in the same picture
        else:
            # world samples of things (not of floor and walls, which are single tracks anyway)
            pts = [None if s.class_name in STUFF_CLASSES
                   else world_sample(s.mask, view, TRACK_SAMPLE) for s in segs]
            cents = [centroid(s.mask, view) if p is None else np.median(p, axis=0)
                     for s, p in zip(segs, pts)]
            self._samples = (seg_frame, pts, cents)
        tracked = self.tracker.update(segs, cents, visible=lambda x: in_view(
            x, view.camera_pose, view.intrinsics, view.depth), points=pts)
        objects = {o.object_id: o for o in tracked}
        t0 = time.perf_counter()
        if network_s is not None:  # a stage a frame skipped is not timed (report.json)
            self.stage_s["network"] = self.stage_s.get("network", 0.0) + network_s
        # instances, depth splits, fragment merging, world samples and tracking
        self.stage_s["segments"] = self.stage_s.get("segments", 0.0) + t0 - t_start - (network_s or 0.0)
        self._attach_parts(frame, objects, part_masks, part_of,
                           seg_frame if network_s is None else None, seg_frame)
        if part_masks:
            self.stage_s["parts"] = time.perf_counter() - t0
        return _Seen(frame.frame_id, view, objects)

    def _attach_parts(self, frame: Frame, objects: dict, part_masks: dict, part_of: dict,
                      reused_from: Frame | None, seg_frame: Frame | None) -> None:
        """Adds to ``objects`` each whole's learned parts, cut to what sticks out of it and
        without what is seen through them. ``reused_from``: the segmented frame whose pieces
        this frame reuses (None: the network ran); a whole whose region and mask are those of
        the last frame keeps its refined part (7 ms a frame in the trials otherwise)."""
        cfg = self.config
        # each whole's fitted body, kept while it stays put (parts.cut_to_protrusion)
        axes = {k: v for k, v in self._body_axes.items() if k in objects}
        last_from, last = self._refined
        reusable = last if reused_from is not None and last_from is reused_from else {}
        refined: dict[str, tuple] = {}

        def cut_and_filter(region, whole, part):
            marked = self._part_candidates.get(part)
            # in a near view, the whole as the frame at its own size shows it: the shrunk
            # view's mug reaches onto the wall and hook behind it, and a fit to those points
            # took them for the handle (parts bench, session 33: wall and body pixels marked
            # as part 2-3x as often)
            if cfg.part_to_protrusion:
                searched = self._part_search.get(whole.class_name)
                whole_px = whole.mask if searched is None else whole.mask & searched
                region, fit = cut_to_protrusion(
                    region, whole_px, frame.depth, frame.intrinsics, frame.camera_pose,
                    cfg.part_axis_voxel_m, cfg.part_axis_residual_m, known=axes.get(whole.object_id),
                    nearest_wall=cfg.part_cut_nearest_wall)
                axes[whole.object_id] = fit
                if cfg.part_best_protrusion and marked is not None and \
                        np.count_nonzero(region) < cfg.min_part_px:
                    offered = marked.over if cfg.part_best_protrusion_min_prob <= 0 else \
                        marked.over | (marked.prob >= cfg.part_best_protrusion_min_prob)
                    region = best_protrusion(
                        offered, marked.prob, whole_px, frame.depth, frame.intrinsics,
                        frame.camera_pose, fit, int(marked.max_share * np.count_nonzero(whole_px)),
                        cfg.part_axis_voxel_m, cfg.part_cut_nearest_wall)
            if cfg.part_seen_through_m > 0:
                region = without_seen_through(region, frame.depth, cfg.part_seen_through_m)
            if cfg.part_unlike_neighbours:
                region = unlike_neighbours(frame.rgb, region, whole.mask,
                                           [o.mask for o in objects.values() if o is not whole])
            # a whole the frame's edge cuts off: the body fitted to what is left of it is no
            # check on the head (live, full181: a hanging mug 0.42 m away in the frame's corner,
            # fitted 58 degrees off its axis, and the cut grew the head's 69 unsure body pixels
            # to 188 along its edge, in 300 frames of one trial), so the head must be as sure
            # as it was calibrated to be
            if region.any():
                on_edge = outline_on_frame_edge(whole.mask)
                if on_edge > cfg.part_none_when_cut_by_frame or (
                        marked is not None and on_edge > cfg.part_sure_when_cut_by_frame
                        and float(marked.prob[region].max()) < marked.sure):
                    return np.zeros_like(region)
            return region

        def refine(region, whole, part):
            kept = reusable.get(whole.object_id)
            if kept is not None and np.array_equal(kept[0], region) and np.array_equal(kept[1], whole.mask):
                refined[whole.object_id] = kept
                return kept[2].copy()
            inputs = (region.copy(), whole.mask.copy())
            region = cut_and_filter(region, whole, part)
            refined[whole.object_id] = (*inputs, region.copy())
            return region

        refines = cfg.part_to_protrusion or cfg.part_seen_through_m > 0 or cfg.part_unlike_neighbours
        for part in attach_parts(objects, part_masks, part_of, cfg.min_part_px,
                                 refine if refines else None):
            objects[part.object_id] = part
        self._body_axes = axes
        self._refined = (seg_frame, refined)


# Pixels a changed one may lie from a pair's window and still count (contact.py reads the
# gap hidden behind something in front of the pair along its silhouette)
CHANGED_NEAR_PX = 8


def contact_window(a: np.ndarray, b: np.ndarray, depth: np.ndarray, valid: np.ndarray,
                   intr: CameraIntrinsics, params: ContactParams) -> tuple[slice, slice] | None:
    """The part of the picture a contact of masks ``a`` and ``b`` reads: where each mask's
    box, grown by how far in pixels two touching points can lie apart, meets the other's
    (None: nowhere, they cannot touch). A mug hanging before a wall reads the wall around the
    mug only; its answer does not depend on the rest of the wall (but for the plane the whole
    wall lies on, contact.whole_plane, which a change elsewhere on the wall moves little).

    Two points touch within ``distance_m`` plus ``2 (erode_px + 1)`` footprints of at most
    ``max_footprint_px`` head-on pixels each; the surface read around a contact
    (vertical.NEAR_M) is larger where the objects are near. Projected from the nearest depth
    of the smaller box's object (the other's points there are as near), with the image's
    largest slant (1 + tan); ``valid``: the pixels with depth."""
    box_a, box_b = mask_box(a), mask_box(b)
    if box_a is None or box_b is None:
        return None
    area = lambda bx: (bx[1] - bx[0]) * (bx[3] - bx[2])  # noqa: E731
    small, (y0, y1, x0, x1) = (a, box_a) if area(box_a) <= area(box_b) else (b, box_b)
    crop = np.s_[y0:y1, x0:x1]
    z = depth[crop][small[crop] & valid[crop]]
    z_near = max(float(z.min()) - NEAR_M, 0.05) if len(z) else 0.05
    slant = 1.0 + max(intr.cy, intr.height - intr.cy) / intr.fy
    touch_px = intr.fy * params.distance_m / z_near + 2 * (params.erode_px + 1) * params.max_footprint_px
    reach = int(np.ceil(slant * max(touch_px, intr.fy * NEAR_M / z_near))) + CHANGED_NEAR_PX
    h, w = a.shape
    y0, x0 = max(box_a[0], box_b[0]) - reach, max(box_a[2], box_b[2]) - reach
    y1, x1 = min(box_a[1], box_b[1]) + reach, min(box_a[3], box_b[3]) + reach
    if y0 >= y1 or x0 >= x1:
        return None
    return slice(max(0, y0), min(h, y1)), slice(max(0, x0), min(w, x1))


class _Answer:
    """Collects the triples, notes and masks of one frame; computes each thing at most once."""

    def __init__(self, frame: Frame, cur: _Seen, p: Perception):
        self.frame, self.cur, self.p = frame, cur, p
        self.triples: list[Triple] = []
        self.notes: list[str] = []
        self.masks: dict[str, ObjectMask] = {}
        self.contacts: dict[tuple[str, str], ContactMask] = {}
        self._contact_cache: dict[frozenset, tuple] = {}
        seg = p._segmented[0] if p._segmented is not None else None
        # the last frame's contact answers hold while its segments (and masks) do, and, on a
        # frame segmented afresh from the same camera pose, for pairs away from what changed
        self._memo, self._changed = {}, None
        if p._reuse_contacts and p._contact_memo_from is seg:
            self._memo = p._contact_memo
        elif p._changed is not None and p._contact_memo_from is p._changed[0]:
            self._memo, self._changed = p._contact_memo, p._changed[1]
        p._contact_memo, p._contact_memo_from = self._contact_cache, seg
        self._prepared: dict = {}  # object id -> contact.Prepared (eroded mask, its points)
        self._motion_cache: dict[str, ObjectMotion | None] = {}
        self._centroids: dict[str, np.ndarray | None] = {}

    def _centroid(self, object_id: str) -> np.ndarray | None:
        """The object's median world point in this frame, computed once (its mask's position
        and its motion's centroid are the same point)."""
        if object_id not in self._centroids:
            self._centroids[object_id] = centroid(self.cur.objects[object_id].mask, self.cur.view)
        return self._centroids[object_id]

    def result(self, iteration: int, stage_s: dict[str, float]) -> tuple[TripleBatch, MaskSet]:
        f = self.frame
        # one answer per distinct triple, in query order
        triples = tuple(dict.fromkeys(self.triples))
        stage_ms = tuple((k, round(v * 1000, 2)) for k, v in sorted(stage_s.items()))
        batch = TripleBatch(f.frame_id, f.stamp, iteration, triples,
                            tuple(dict.fromkeys(self.notes)), stage_ms)
        masks = MaskSet(f.frame_id, f.stamp, tuple(self.masks.values()), tuple(self.contacts.values()))
        return batch, masks

    def _visible(self, object_id: str, role: str, q: Query) -> TrackedObject | None:
        obj = self.cur.objects.get(object_id)
        if obj is not None:
            return obj
        if object_id in self.p.tracker.known_ids():
            self.notes.append(f"{q.predicate} {q.subject} {q.object}: {role} {object_id} not in view")
        else:
            self.notes.append(f"{q.predicate} {q.subject} {q.object}: unknown object {object_id!r}")
        return None

    def _show(self, obj: TrackedObject) -> None:
        if obj.object_id not in self.masks:
            c = self._centroid(obj.object_id)  # where the agent can look or reach
            pos = None if c is None else (float(c[0]), float(c[1]), float(c[2]))
            self.masks[obj.object_id] = ObjectMask(obj.object_id, obj.class_name, obj.mask,
                                                   position=pos)

    def add(self, q: Query) -> None:
        if q.predicate == "objects":
            for obj in self.cur.objects.values():
                if not q.subject or q.subject == obj.class_name:
                    self.triples.append(Triple("is_a", obj.object_id, obj.class_name))
                    self._show(obj)
            for obj in self.cur.objects.values():  # each learned part names its whole
                whole = next((w for w in self.cur.objects if w != obj.object_id
                              and obj.object_id.startswith(w + "_")), None)
                if whole is not None and obj.object_id in self.masks:
                    self.triples.append(Triple("has_part", whole, obj.object_id))
            return
        s = self._visible(q.subject, "subject", q)
        if s is None:
            return
        if q.object:
            if q.predicate == "relative_movement" and q.object == FLOOR:
                others = [FLOOR]
            else:
                o = self._visible(q.object, "object", q)
                if o is None:
                    return
                others = [o.object_id]
        else:
            others = [i for i in self.cur.objects if i != s.object_id and not related(i, s.object_id)]
            if q.predicate == "relative_movement" and FLOOR not in others:
                others.append(FLOOR)
        for oid in others:
            if q.predicate == "contact":
                self._contact(s, self.cur.objects[oid])
            else:
                self._movement(s, oid, q)

    def _contact(self, s: TrackedObject, o: TrackedObject) -> None:
        key = frozenset((s.object_id, o.object_id))
        if key not in self._contact_cache and key in self._memo:
            first, r, masks, _below = self._memo[key]
            mine = (s.mask, o.mask) if first == s.object_id else (o.mask, s.mask)
            # the same masks and picture where the contact reads them: the same answer
            # (with the looser test a pair seen touching is held to: the farthest it reads)
            win = contact_window(s.mask, o.mask, self.frame.depth, self.cur.view.valid,
                                 self.frame.intrinsics, self.p._keep_params)
            if (not r.in_contact if win is None else (
                    all(np.array_equal(m[win], k[win]) for m, k in zip(mine, masks))
                    and (self._changed is None or not self._changed[win].any()))):
                self.p.contacts_reused += 1
                if r.in_contact:
                    self.p._touching[key] = self.frame.stamp
                self._contact_cache[key] = self._memo[key]
        if key not in self._contact_cache:
            t0 = time.perf_counter()
            f, p = self.frame, self.p
            seen_only = bool({s.class_name, o.class_name} & set(p.config.contact_no_hidden_with))
            params = p._contact_params_seen if seen_only else p._contact_params
            for obj in (s, o):
                if obj.object_id not in self._prepared:
                    self._prepared[obj.object_id] = prepare(
                        obj.mask, f.depth, f.intrinsics, params,
                        keep_thin=obj.class_name in p.config.contact_keep_thin_classes,
                        planar=obj.class_name in p.config.contact_plane_classes)
            a, b = self._prepared[s.object_id], self._prepared[o.object_id]
            r = contact_prepared(a, b, f.depth, f.intrinsics, params)
            last = p._touching.get(key)
            if not r.in_contact and p.config.contact_keep_factor > 1 and last is not None \
                    and 0 <= f.stamp - last <= p.config.contact_keep_s:
                # touching a moment ago: it still is unless the looser test fails too
                keep = p._keep_params_seen if seen_only else p._keep_params
                r = contact_prepared(a, b, f.depth, f.intrinsics, keep)
            if r.in_contact:
                p._touching[key] = f.stamp
                if len(p._touching) > 512:  # forget pairs not seen touching lately
                    p._touching = {k: t for k, t in p._touching.items()
                                   if f.stamp - t <= p.config.contact_keep_s}
            # copies: a track's mask may be changed in place by the next frame's tracking
            self._contact_cache[key] = (s.object_id, r, (s.mask.copy(), o.mask.copy()), {})
            st = self.p.stage_s
            st["contact"] = st.get("contact", 0.0) + time.perf_counter() - t0
        first, r, _masks, below = self._contact_cache[key]
        mask_s, mask_o = (r.mask_a, r.mask_b) if first == s.object_id else (r.mask_b, r.mask_a)
        px = self.p.config.contact_cut_border_px
        if not r.in_contact and px > 0 and cut_off_together(s.mask, o.mask, px, CUT_NEAR_PX):
            self.notes.append(f"contact {s.object_id} {o.object_id}: {NOT_DENIED}")
            return
        self.triples.append(Triple("contacts", s.object_id, o.object_id, negated=not r.in_contact))
        self._show(s)
        self._show(o)
        if r.in_contact:
            self.contacts.setdefault(
                (s.object_id, o.object_id), ContactMask(s.object_id, o.object_id, mask_s, mask_o)
            )
            f = self.frame
            ids = {"s": s.object_id, "o": o.object_id}
            order = (s.object_id, o.object_id)
            if order not in below:
                below[order] = vertical_order(s.mask, o.mask, mask_s, mask_o, f.depth,
                                              f.intrinsics, f.camera_pose)
            for lower, upper, negated in below[order]:
                self.triples.append(Triple("below", ids[lower], ids[upper], negated=negated))

    def _motion(self, object_id: str) -> ObjectMotion | None:
        if object_id not in self._motion_cache:
            prev = self.p._prev
            m = None
            if prev is not None and object_id in prev.objects:
                t0 = time.perf_counter()
                m = object_motion(
                    prev.view,
                    self.cur.view,
                    prev.objects[object_id].mask,
                    self.cur.objects[object_id].mask,
                    self.p._flow_params,
                    cur_centroid=self._centroid(object_id),
                )
                st = self.p.stage_s
                st["flow"] = st.get("flow", 0.0) + time.perf_counter() - t0
            self._motion_cache[object_id] = m
        return self._motion_cache[object_id]

    def _why(self, object_id: str) -> str:
        prev = self.p._prev
        if prev is None:
            return "no previous frame"
        if object_id not in prev.objects:
            return f"{object_id} not in the previous frame"
        return f"too few tracked features for {object_id}"

    def _movement(self, s: TrackedObject, oid: str, q: Query) -> None:
        ms = self._motion(s.object_id)
        if ms is None:
            self.notes.append(f"relative_movement {s.object_id} {oid}: {self._why(s.object_id)}")
            return
        self._show(s)
        if oid == FLOOR:
            down = moves_down(ms, self.p._flow_params)
            self.triples.append(Triple("moves_down", s.object_id, FLOOR, negated=not down))
            if not down and still(ms, self.p._flow_params):
                # what ends a Movement situation (axiom-free persistence in the rules)
                self.triples.append(Triple("stillness", s.object_id, FLOOR))
            return
        mo = self._motion(oid)
        if mo is None:
            self.notes.append(f"relative_movement {s.object_id} {oid}: {self._why(oid)}")
            return
        label, _ = classify_relative(ms, mo, self.p._flow_params)
        self.triples.append(Triple(label, s.object_id, oid))
        self._show(self.cur.objects[oid])
