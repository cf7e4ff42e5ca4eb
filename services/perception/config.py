"""Perception service settings: one frozen dataclass with defaults that work locally."""

from __future__ import annotations

from dataclasses import dataclass, replace

from .contact import ContactParams
from .flow import FlowParams
from .precision import check_precision
from .tracker import TrackerParams


@dataclass(frozen=True, slots=True)
class PerceptionConfig:
    model_root: str = "var/models"  # where seg-vNNNN directories live
    # torch threads for the network (0: torch's default, the core count). One: on this 2-core
    # machine, beside the simulation and the other services, 3-minute soaks (no training) ran
    # the loop at 6.7 / 7.5 Hz (first / last third) with the default 2 and 8.5 / 8.9 Hz with
    # 1 (network median 55 -> 39-52 ms). A perception host with cores to spare: set 0.
    threads: int = 1
    # the network's arithmetic: "auto" = bfloat16 where the CPU has it natively (precision.py;
    # network 20 -> 8 ms, same class on 99.9 % of pixels), else float32
    precision: str = "auto"
    camera: str = "head_cam"  # the camera whose frames are answered
    min_segment_px: int = 20  # connected components smaller than this are noise
    # A frame whose median depth is under near_view_m is shrunk by near_view_scale before the
    # network sees it, as if seen from farther (segmentation.view_scale; 0: off), except where
    # the frame at its own size says a class of near_view_keep. The agent's goals look from
    # 0.45-0.55 m; the base network was trained on views from 0.6-1.6 m. Perception bench, the
    # same model and seeds: Hook IoU 0.832 -> 0.890, Mug 0.903 -> 0.916 (goal looks: Hook
    # 0.61 -> 0.86); step p50 51.5 -> 55.9 ms (the same hour). The part heads still look in,
    # and parts are cut to, the wholes of the frame at its own size (README: measured).
    near_view_m: float = 0.75
    near_view_scale: float = 0.7
    # ... but where the frame at its own size says one of these classes, that stands (the
    # network runs twice on a near frame then: predict 23-28 ms against 14-16, measured)
    near_view_keep: tuple[str, ...] = ("Mug",)
    # The segments of the last frame the network ran on (its labels, depth splits, joined
    # fragments, part masks) are reused for a frame taken from the same camera pose in which
    # at most this many pixels changed (by more than unchanged_depth_m or unchanged_rgb
    # levels): a still scene seen from a still head gives the same picture, and so the same
    # segments (-1: always run the network). A camera with
    # sensor noise never gives the same picture twice; there this does nothing.
    unchanged_max_px: int = 10
    unchanged_depth_m: float = 0.002
    unchanged_rgb: int = 8
    # A frame from the camera pose of the last one the network ran on, whose changed pixels
    # lie in a box of at most this share of the frame, runs the network on that box (with
    # context around it) and keeps the last run's logits elsewhere (segmentation.LogitsMemo;
    # 0: always the whole frame). A carried or swinging mug seen from a still head. README:
    # measured
    region_max_share: float = 0.5
    # a piece of these classes whose mean network probability is under min_confidence is
    # not an object (segmentation.drop_unsure; 0: keep all). Not hooks: a thin hook's mean is
    # its edges' (at 0.6, 13 of 153 real hook pieces went, with 8 of 26 false ones); not the
    # gripper: holding a mug it is unsure and would vanish, and with it Transportation
    # (perception bench, carries: Gripper IoU 0.17 -> 0). README: measured
    min_confidence: float = 0.6
    confidence_classes: tuple[str, ...] = ("Mug", "Table", "Rack")
    # Hook pixels at least this likely Mug, in pieces touching a mug, are the mug's
    # (segmentation.reclaim_second_choice; 0: off). A hanging mug's handle, with the hook
    # through it, was labelled Hook in every miss of the learned part on hanging mugs. At
    # 0.2, with a head learnt without it, the bench's on-hook detection went 0.76 -> 0.86
    # and Mug / Hook IoU 0.86 / 0.83 -> 0.86 / 0.87, but contact precision 0.86 -> 0.84. Both
    # demo runs that also collected their exemplars with it learnt much worse heads (off-hook
    # detection 0.44-0.60, against 0.90), and one hung 3 of 5: off (part_learning/README.md)
    hook_as_mug_min_prob: float = 0.0
    # ... but offered only to the mug's part heads: pixels of part_from_classes at least
    # part_from_min_prob likely Mug, in pieces touching a mug, become the mug's where a head
    # marks them as its part, and keep their label elsewhere (0: off). Exemplars are collected
    # before any head exists, so what a head learns from is untouched. At 0.1, or with Table
    # and Floor pixels too, some heads found more handles and others fewer (three heads,
    # session 35). With part_best_protrusion (session 42), 0.2 -> 0.1: on-hook detection of
    # four heads 0.811 / 0.784 / 0.730 / 0.784 -> 0.865 / 0.838 / 0.730 / 0.865, precision
    # within 0.01, off hooks the same but for one frame each way in two (0.05: on hooks 0.865
    # / 0.838 / 0.838 / 0.892, but one head's precision 0.934 -> 0.897). README: measured
    part_from_classes: tuple[str, ...] = ("Hook",)
    part_from_min_prob: float = 0.1
    # objects smaller than this once pieces are joined are not reported: on the identity
    # tour of `hang bench perception` 20 -> 40 px took mislabelled blobs 37 -> 22 of 4 scenes
    min_object_px: int = 40
    # ... nor objects of these classes whose mask has no pixel with all 8 neighbours in it: a
    # sliver 1 px wide along another object's edge, where the colours blend (a Table strip at
    # a mug's side on the floor, a Mug strip on a table); on the perception bench such
    # slivers were 7 of 17 missed contacts (README: measured)
    solid_classes: tuple[str, ...] = ("Mug", "Table")
    # ... nor segments of these classes whose points lie nearly all (stuff_patch_share) within
    # stuff_patch_m of the plane of a wall or the floor in view: patches of it, mislabelled; their
    # pixels go back to it (stuff_patches.py; live, one made a free hook "taken"; () turns it off)
    stuff_patch_classes: tuple[str, ...] = ("Mug",)
    stuff_patch_m: float = 0.01
    stuff_patch_share: float = 0.7
    # ... unless more than this share of its points lie stuff_patch_off_m or farther from every
    # such plane: a mug on the floor seen from above, its inside bottom on the floor's plane and
    # its rim 8-10 cm over it (parts bench: 25-27 % of the points; true patches at most 1.5 %)
    stuff_patch_off_m: float = 0.03
    stuff_patch_off_share: float = 0.1
    # a learned part on an object: smaller regions are not reported (a handle of a mug 40 px
    # across is 50-90 px; the part head marks a piece of it). 4, not 8 (session 44): on hooks
    # the whole-object network often leaves a dark handle out of the mug's mask but for its
    # roots, and the 3-6 px the cut keeps there are the handle. Parts bench, 10 scenes from
    # seed 720000, four heads: on-hook detection +0.06-0.09, off hooks +0.02-0.04, precision
    # -0.014 to +0.03; from 710000, two heads, on hooks +0.05 and +0.11 (part_learning README)
    min_part_px: int = 4
    # ... cut to the protrusion of its whole that it lies on (parts.cut_to_protrusion): held
    # out, off hooks, precision 0.36 -> 0.58 at detection 0.59 -> 0.55 (part_learning/README.md)
    part_to_protrusion: bool = True
    # ... and where the cut leaves nothing, the protruding piece the head marked most surely
    # before its share limit (parts.best_protrusion). Parts bench (10 scenes from seed
    # 710000), off hooks precision / detection, four demo heads: full177 0.948 / 0.717 ->
    # 0.938 / 0.830, full176 0.906 / 0.774 -> 0.906 / 0.792, full161 0.985 / 0.868 -> 0.958 /
    # 0.925, full178 0.974 / 0.868 -> 0.971 / 0.925; on hooks detection the same, precision
    # 0.01 lower or the same (part_learning/README.md)
    part_best_protrusion: bool = True
    # ... where a pixel lies above or below the fitted body, it sticks out only if it lies
    # further out than the body's nearest slice (parts.cut_to_protrusion): a mug's rim the
    # head marked, which the body was fitted without, is no protrusion (it was: every such
    # pixel counted as sticking out). Parts bench, six heads, with the refit of session 54
    # and the normals' square direction as a fit candidate, means, 720000 / 740000: off-hook
    # precision 0.83 / 0.85 -> 0.90 / 0.94, on hooks 0.86 / 0.88 -> 0.88 / 0.90; on-hook
    # detection 0.83 / 0.90 -> 0.83 / 0.87, off hooks 0.85 / 0.87 -> 0.85 / 0.89; with the
    # normals' along direction too, on hooks 0.83 / 0.90 and 0.91 / 0.94 (part_learning/README.md)
    part_cut_nearest_wall: bool = True
    # ... counting, for that piece, every pixel the head gives at least this (0: only those
    # over its threshold). 0.01, four heads, 30 scenes: off-hook detection +0.045 / +0.03,
    # precision -0.013 / -0.02, on hooks precision -0.01 to -0.03: a trade, off (session 49,
    # part_learning/README.md)
    part_best_protrusion_min_prob: float = 0.0
    # ... and without what looks like an object next to it (parts.unlike_neighbours): the rod of
    # the hook through a mug's handle, which the whole-object network gives to the mug. Parts
    # bench (10 scenes from 720000, 20 from 740000), four heads, the same head without / with:
    # precision +0.01 to +0.07 on and off hooks (on hooks from 740000: 0.88 -> 0.94, 0.81 ->
    # 0.87, 0.85 -> 0.90, 0.81 -> 0.88), detection within 0.02 of before (part_learning README)
    part_unlike_neighbours: bool = True
    part_axis_voxel_m: float = 0.003  # slice thickness / 3 of the axis fit
    part_axis_residual_m: float = 0.018  # a worse fit is no body of revolution: part unchanged
    # ... and without what is seen through it: pieces of it this much behind the piece next to
    # them (parts.without_seen_through: the wall in a hanging mug's handle; 0: off). Parts
    # bench, full135's head: on hooks precision / detection 0.922 / 0.757 -> 0.961 / 0.811,
    # off hooks 0.887 / 0.792 -> 0.997 / 0.811 (part_learning/README.md)
    part_seen_through_m: float = 0.03
    # The heads look at each whole as perception's objects are (split at depth jumps, the
    # split_* fields below), not at the network's connected pieces: those also hold the wall
    # seen past a light mug's rim, which the head, given depth, took for what sticks out most,
    # and its share limit kept it, not the handle (part_learning/README.md, session 53)
    part_wholes_split: bool = True
    # a whole more than this share of whose outline is the frame's edge keeps a part only
    # where its head is, somewhere on it, as sure as its own calibrated threshold (1: off;
    # parts.outline_on_frame_edge): the body fitted to what the frame leaves is no check. Parts
    # bench, four demo heads (10 scenes from 710000): the same but for one on-hook view of one
    # head (0.865 -> 0.838), off-hook precision the same or up to 0.003 higher; live, it took
    # away one head's false part on a hanging mug in the frame's corner, not another's, which
    # was sure of it (part_learning/README.md)
    part_sure_when_cut_by_frame: float = 0.2
    # ... and a whole more than this share of whose outline is the frame's edge has no part
    # at all (1: off; session 52, measured and left off). At 0.35: parts bench, four demo
    # heads, on hooks precision +0.02-0.04 and detection -0.03-0.06 on 720000, the same on
    # 740000; live (full215), on-hook precision 0.93 with the demo's mug in the frame's corner
    # no longer its worst, but that mug's handle found in 61 % of its frames (81-99 % in
    # full213, full214, full216), on-hook detection 0.81 (part_learning/README.md)
    part_none_when_cut_by_frame: float = 1.0
    # A learned part's pixels are those its head gives at least its threshold, or this if
    # lower (1: the head's own). A head's threshold (0.3-0.5) is calibrated on hanging mugs
    # like those it learnt from; elsewhere it is less sure of the same handles and ranks them
    # no worse. With the cut and the seen-through filter after it, four heads on the parts
    # bench, detection on / off hooks 0.74 / 0.58 -> 0.80 / 0.79 (means), precision
    # 0.97 / 0.99 -> 0.93 / 0.96, the lowest 0.88 (part_learning/README.md)
    part_threshold_max: float = 0.05
    # pieces of these classes closer than this in 3D are one object (fragments.py): a hook
    # cut in two by the handle hanging on it, a table cut by the mugs in front of it
    merge_classes: tuple[str, ...] = ("Hook", "Table")
    merge_gap_m: float = 0.02
    merge_bridge_m: float = 0.15  # ... or this far apart with only something nearer between
    # one piece of these classes is split where depth jumps by this much (depth_split.py): two
    # mugs overlapping in the picture; pieces still this close in 3D stay one object. Hooks
    # too: looking along the wall, the next hook's arm 30 cm behind touched the nearer hook in
    # the picture, and live one hook track took both (the farther one, free, was never seen)
    split_classes: tuple[str, ...] = ("Mug", "Hook")
    split_jump_m: float = 0.03
    split_rejoin_m: float = 0.025
    split_object_px: int = 120  # a smaller piece is not an object of its own
    split_drop_m: float = 0.1  # ... and if this far from every object, not part of one either
    # a crumb (a piece under min_segment_px) this much deeper or nearer than the object pixel
    # next to it is no part of it (wall seen past a mug's edge; at 10 cm, crumbs of hooks
    # seen end-on went too, and 3 of 23 hook-mug contacts on the bench)
    split_crumb_drop_m: float = 0.2
    # contact (metres)
    contact_distance_m: float = 0.01  # physical gap; pixel allowance is added (README: measured)
    contact_min_points: int = 4
    contact_thin_min_points: int = 2  # for objects thinner than contact_min_points px (hooks)
    contact_erode_px: int = 1
    # ... but thin pieces of these classes' masks, which the erosion would remove whole, are
    # kept (contact.erode): a small mug's handle is 1-2 px wide, and a hook's tip touches it
    # there; on the perception bench hook-mug contacts found 28 -> 35 of 35, none false
    contact_keep_thin_classes: tuple[str, ...] = ("Mug", "Hook")
    contact_max_points: int = 3000
    contact_max_footprint_px: float = 3.0
    contact_occluded_gap_m: float = 0.04  # hidden contact behind a silhouette (contact.py)
    # ... not with these: a floor or wall is seen wherever a thing meets it (a wall behind a
    # hanging mug is a few cm behind its silhouette: 14 of 16 false contacts on the bench)
    contact_no_hidden_with: tuple[str, ...] = ("Floor", "Wall")
    # objects of these classes are planes: what touches one must lie near its fitted plane,
    # not only near its (long, at a grazing angle) pixels (contact.py). On the perception
    # bench, Wall: mug-wall false contacts at 27 and 30 mm gone, recall unchanged; Floor as
    # well changed nothing there, and is a plane by the same argument
    contact_plane_classes: tuple[str, ...] = ("Floor", "Wall")
    # ... within this gap of the plane (None: contact_distance_m). A plane fitted to hundreds
    # of points is exact; contact_distance_m's 10 mm is for sparse points of curved things (a
    # hook's tip in a handle). Perception bench, base model of full94: 0.01 -> 0.005, precision
    # 0.914 -> 0.949 (three of six answers on a mug 7.6 mm off the wall gone), floor contacts
    # found 11 of 11 either way; 0.003 gave the same
    contact_plane_distance_m: float | None = 0.005
    # ... and only the points not seen through the rest of the object, past a depth jump of
    # this much, count (contact._on_plane; 0: all count): the wall in a hanging mug's handle,
    # labelled mug, lies on the wall's plane (perception bench: false mug-wall contacts
    # 4 -> 1, 11 -> 4 and 3 -> 1 on seeds 950000, 960000 and 970000; one mug-floor contact
    # of 80 lost on 950000, recall otherwise the same)
    contact_plane_seen_through_m: float = 0.03
    # two objects both cut off by one side of the image (a mask within this many pixels of
    # it), near each other along it, may touch just out of view: no contact seen is then no
    # answer, not "-contacts" (on the
    # perception bench, mugs on a table seen only down to their middle were denied a contact
    # that holds; live, such a denial can end a believed Support). 0: always answer.
    contact_cut_border_px: int = 2
    # A pair seen touching keeps touching while the looser test holds (a Schmitt trigger): the
    # distance and the hidden-contact gap times contact_keep_factor, for contact_keep_s after
    # it was last seen touching (1 or 0: off). A mug hanging on its hook rocks a little (the
    # sim's truth says touching throughout), and its contact was read in 4-5 frames of 6; on
    # 18 still looks of 25 frames at the demo's hook wall, answers that flipped 15 -> 8 (1.5)
    # -> 1 (2.0), no more false ones (README: measured)
    contact_keep_factor: float = 2.0
    contact_keep_s: float = 0.5
    # movement (metres per second, from frame stamps)
    approach_mps: float = 0.03
    moves_down_mps: float = 0.03
    flow_max_corners: int = 40
    flow_win_size: int = 15
    flow_max_level: int = 2
    max_frame_gap_s: float = 1.0  # older previous frame -> no movement answer this frame
    max_camera_jump_m: float = 0.05  # camera moved more between frames -> no flow this frame
    max_camera_turn_deg: float = 8.0
    # identity
    track_min_iou: float = 0.2
    track_max_centroid_m: float = 0.08
    # frames a track survives where it should have been seen / out of view (tracker.py)
    track_max_missed: int = 30
    track_max_unseen: int = 9000
    track_min_hits: int = 3  # frames running before a new object gets an id (tracker.py)
    # the self filter (self_filter.py): pixels within this of the robot's gripper, where the
    # frame says it was, are the gripper's whatever the network says (0: off)
    self_filter_margin_m: float = 0.004

    def __post_init__(self) -> None:
        if not 0.0 < self.part_threshold_max <= 1.0:
            raise ValueError("PerceptionConfig.part_threshold_max must be in (0, 1], "
                             f"got {self.part_threshold_max}")
        if self.part_seen_through_m < 0:
            raise ValueError("PerceptionConfig.part_seen_through_m must be >= 0 (0: off), "
                             f"got {self.part_seen_through_m}")
        check_precision(self.precision)
        for name in ("contact_distance_m", "approach_mps", "moves_down_mps", "max_frame_gap_s"):
            if getattr(self, name) <= 0:
                raise ValueError(f"PerceptionConfig.{name} must be > 0, got {getattr(self, name)}")
        if self.contact_plane_seen_through_m < 0:
            raise ValueError("PerceptionConfig.contact_plane_seen_through_m must be >= 0 (0: off), "
                             f"got {self.contact_plane_seen_through_m}")
        if self.contact_plane_distance_m is not None and self.contact_plane_distance_m <= 0:
            raise ValueError("PerceptionConfig.contact_plane_distance_m must be > 0 "
                             f"(None: contact_distance_m), got {self.contact_plane_distance_m}")
        if self.stuff_patch_off_m <= self.stuff_patch_m or not 0.0 <= self.stuff_patch_off_share <= 1.0:
            raise ValueError("PerceptionConfig.stuff_patch_off_m must be > stuff_patch_m and "
                             "stuff_patch_off_share in [0, 1] (1: off), got "
                             f"{self.stuff_patch_off_m}, {self.stuff_patch_off_share}")
        if self.stuff_patch_m <= 0 or not 0.0 < self.stuff_patch_share <= 1.0:
            raise ValueError("PerceptionConfig.stuff_patch_m must be > 0 and stuff_patch_share in "
                             f"(0, 1], got {self.stuff_patch_m}, {self.stuff_patch_share}")
        if self.self_filter_margin_m < 0:
            raise ValueError(f"PerceptionConfig.self_filter_margin_m must be >= 0 (0: off), got {self.self_filter_margin_m}")
        if self.contact_keep_factor < 1 or self.contact_keep_s < 0:
            raise ValueError("PerceptionConfig.contact_keep_factor must be >= 1 and contact_keep_s >= 0")
        if self.contact_cut_border_px < 0:
            raise ValueError("PerceptionConfig.contact_cut_border_px must be >= 0 (0: always answer)")
        if self.contact_min_points < 1:
            raise ValueError("PerceptionConfig.contact_min_points must be >= 1")
        if self.threads < 0:
            raise ValueError(f"PerceptionConfig.threads must be >= 0 (0: torch's default), got {self.threads}")
        if self.near_view_m < 0 or not 0.0 < self.near_view_scale <= 1.0:
            raise ValueError("PerceptionConfig.near_view_m must be >= 0 (0: off) and near_view_scale"
                             f" in (0, 1], got {self.near_view_m} and {self.near_view_scale}")
        for name in ("hook_as_mug_min_prob", "part_from_min_prob", "region_max_share",
                     "part_best_protrusion_min_prob"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"PerceptionConfig.{name} must be in [0, 1] (0: off), got {getattr(self, name)}")
        for name in ("part_sure_when_cut_by_frame", "part_none_when_cut_by_frame"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"PerceptionConfig.{name} must be in [0, 1] (1: off), got {getattr(self, name)}")
        if not 1 <= self.contact_thin_min_points <= self.contact_min_points:
            raise ValueError("PerceptionConfig.contact_thin_min_points must be in"
                             " [1, contact_min_points]")

    def near_view(self) -> tuple[float, float, tuple[str, ...]]:
        """(metres, scale, kept classes) for ``SegModel.predict``."""
        return (self.near_view_m, self.near_view_scale, self.near_view_keep)

    def reclaim_rules(self) -> tuple[tuple[str, str, float], ...]:
        """(from class, to class, min probability) for ``SegModel.predict``."""
        return (("Hook", "Mug", self.hook_as_mug_min_prob),) if self.hook_as_mug_min_prob > 0 else ()

    def part_reclaim_rules(self) -> tuple[tuple[str, str, float], ...]:
        """Rules whose pixels only the part heads may take (``SegModel.predict``)."""
        if self.part_from_min_prob <= 0:
            return ()
        return tuple((name, "Mug", self.part_from_min_prob) for name in self.part_from_classes)

    def confidence_floors(self) -> dict[str, float] | None:
        """class -> the least mean probability of its pieces (SegModel.predict)."""
        if self.min_confidence <= 0:
            return None
        return {name: self.min_confidence for name in self.confidence_classes}

    def contact_keep_params(self) -> ContactParams:
        """The looser test a pair seen touching is held to (``contact_keep_factor``)."""
        p, k = self.contact_params(), self.contact_keep_factor
        plane = None if p.plane_distance_m is None else p.plane_distance_m * k
        return replace(p, distance_m=p.distance_m * k, occluded_gap_m=p.occluded_gap_m * k,
                       plane_distance_m=plane)

    def contact_params(self) -> ContactParams:
        return ContactParams(
            distance_m=self.contact_distance_m, min_points=self.contact_min_points,
            thin_min_points=self.contact_thin_min_points, erode_px=self.contact_erode_px,
            max_points=self.contact_max_points, max_footprint_px=self.contact_max_footprint_px,
            occluded_gap_m=self.contact_occluded_gap_m, plane_distance_m=self.contact_plane_distance_m,
            plane_seen_through_m=self.contact_plane_seen_through_m,
        )

    def flow_params(self) -> FlowParams:
        return FlowParams(
            max_corners=self.flow_max_corners, win_size=self.flow_win_size,
            max_level=self.flow_max_level, approach_mps=self.approach_mps,
            moves_down_mps=self.moves_down_mps,
        )

    def tracker_params(self) -> TrackerParams:
        return TrackerParams(self.track_min_iou, self.track_max_centroid_m, self.track_max_missed,
                             self.track_max_unseen, min_hits=self.track_min_hits)
