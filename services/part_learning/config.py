"""Part-learning service settings."""

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class PartLearningConfig:
    store_dir: str = "var/exemplars"
    model_root: str = "var/models"
    camera: str = "head_cam"
    min_exemplars: int = 12  # train when a concept has this many
    # ... from at least this many situations (mugs watched on hooks). Five live demo runs:
    # heads trained on two situations' views marked 7-29 % of the mugs they saw, 7-33 % of
    # it on the true handle; on three or four, 5-7 %, 21-69 % on the handle. Three also lets
    # validation hold whole situations out.
    min_situations: int = 3
    # ... seen from at least this many camera views (``view_apart_m`` apart, or looking
    # ``view_apart_deg`` away: core.distinct_views). A count of exemplars says little of how
    # varied they are: once perception ran at 39 ms a frame, a demo run (full108) had its 24
    # within 2 s of the concept, from one look at three mugs, and its head found the part
    # with precision 0.51 on and off hooks (0.82-0.86 off hooks in the runs before).
    min_views: int = 4
    view_apart_m: float = 0.10
    view_apart_deg: float = 15.0
    retrain_growth: float = 2.0  # retrain again when the count has grown by this factor
    # ... or when the situations its exemplars come from have grown by this factor (0: off).
    # Variety, not count, makes a head see the part elsewhere: on one demo run's store
    # (full190), heads trained on 21 exemplars from 8 situations (the mugs the agent hung in
    # its trials included) against 28 from the first 3, two seeds each, 30 held-out scenes:
    # off-hook detection 0.76 -> 0.84, on-hook 0.81 -> 0.86. Live (full191-193, each
    # retrained once) the second heads against the first, twelve bench pairs: off-hook
    # detection 0.74 -> 0.84, but precision 0.91 / 0.87 -> 0.83 / 0.83 on / off hooks: a
    # trade. The count rule alone had never retrained (44 exemplars, 56 needed). Part README,
    # "Retraining on new situations".
    retrain_situation_growth: float = 2.0
    # ... or first train with this many once no new one came for quiet_s (0: never)
    quiet_min_exemplars: int = 12
    quiet_s: float = 0.0
    max_exemplars_per_concept: int = 200
    part_radius_m: float = 0.025  # geodesic growth of the contact mask (labels.py)
    part_max_step_m: float = 0.008
    bearing_radius_m: float = 0.015  # labels.load_bearing: supporter points this close...
    bearing_cone_deg: float = 50.0  # ...and within this cone below a contact pixel
    # The grown label cut to the protrusion of the supportee's body it lies on, as perception
    # cuts what the head finds (perception/parts.py: cut_to_protrusion; unchanged where no
    # body of revolution fits). Off: `hang bench labels` finds 19 % of the grown labels'
    # pixels on the true handle and 54 % of the cut ones, but heads trained on cut labels
    # scored no better on the parts bench (two stores), and live (full117) fewer views gave a
    # label, the first training came at 26 exemplars, and after one good hang the solver
    # found no pose twice (a timeout; "part not seen" from four sides). Part README.
    label_to_protrusion: bool = False
    min_part_px: int = 8  # smaller (grown, cut) parts are not worth storing
    # Label pixels that look like the supporter are the supporter (perception.parts.colour_unlike):
    # where the whole-object network gave a piece of the hook to the mug (the rod through the
    # handle), the contact grows over it. Colours are told apart by their ``colour_neighbours``
    # nearest samples (CIE Lab, lightness weighted ``colour_lightness_weight``); a view in
    # which supporter and supportee are not told apart ``colour_separation_min`` of the time
    # gives no exemplar (``looks_like_supporter``).
    label_unlike_supporter: bool = False
    colour_neighbours: int = 7
    colour_lightness_weight: float = 0.5
    colour_separation_min: float = 0.9
    # An exemplar shows a supporter holding its supportee up alone: none is taken while the
    # supportee is believed to move, while it touches one of ``holder_classes`` (the agent's
    # own hand: a mug it is hanging is held by it, not yet by the hook), nor until the support
    # has held, with neither, for ``settle_s`` (frame time; a just-released mug still swings
    # before its movement is believed). Demo run full114: ten exemplars of a mug in the
    # gripper at the hook and fifteen of it swinging after release (labels on its rim) took
    # a head trained on the store's 200 from off-hook precision 0.79 to 0.36 (parts bench).
    settle_s: float = 1.0
    holder_classes: tuple[str, ...] = ("Gripper",)
    # Only views with the whole supportee in the picture (off): a mug cut off by the frame's
    # edge gives the head a crop and a part share that are not the mug's. Offline, on demo
    # run full115's first 103 exemplars (75 cut off) its head's off-hook precision went
    # 0.30 -> 0.73 without them, but live (full116) the demo's near looks then stored
    # exemplars of two mugs only, the quiet trigger trained on them, and the part was found
    # on 15 % of the mugs off hooks. The share limit leaves cut-off views out instead
    # (trainer.label_share_limit). Part README, "Which views make an exemplar".
    whole_in_view: bool = False
    finetune_steps: int = 400  # part-head training steps (batch 16: 0.15 s each on one idle core)
    # ... and the seconds they may take (0: no limit): the schedule ends with whichever comes
    # first (perception.train.optimise), so a slow hour gives a head trained on fewer steps,
    # not a concept that waits for one. 400 steps took 35-70 s on a bfloat16 CPU, 381 s in a
    # busy hour on a float32 one (session 45), against the 5 minutes from concept to live
    # model the issue allows. README, "A time budget for training".
    finetune_budget_s: float = 240.0
    # torch threads of the training process. One: beside the running services (perception,
    # sim, reasoning busy on 2 cores) a step took 0.21-0.30 s on one thread and 0.7-3.7 s on
    # two, alternated in one process (OpenMP's threads wait for each other when one is
    # descheduled); live, 400 steps took 395 s on two. A machine with cores to spare: raise it.
    train_threads: int = 1
    # Added to the training process's niceness (0: the training competes as an equal). Where
    # the two cores are short, a higher value lets the loop go first. Measured with two busy
    # loops beside the demo (session 48): at 10 the first training took 260 s (273 steps on
    # its time budget) against 112 s (400 steps) at 0, and the loop ran as fast either way
    # (14.4 / 14.2 Hz meanwhile): it is held to the camera's rate, not starved by the training.
    # README, "Training at a lower priority".
    train_nice: int = 0
    dedup_bits: int = 12  # perceptual-hash distance under which two views are "the same"
    # ... or a view of the object from where the camera stood for a stored one, within this
    # far and this much turned (0: by the hash only). A hanging mug that rocks a little
    # changes the hash from frame to frame: in demo run full202, 18 of the first training's
    # 30 exemplars were of one mug, all from one camera pose, 2 s of frames.
    same_view_m: float = 0.02
    same_view_deg: float = 2.0
    frame_memory: int = 60  # frames kept to pair with masks that arrive later
    train_concepts: tuple[str, ...] = ()  # only these concepts are trained; () = every one
    announce_s: float = 5.0  # the newest learned model is announced again this often (node.py)

    @property
    def least_exemplars(self) -> int:
        """The fewest exemplars a training may use: with the quiet trigger on, its minimum
        (a demo run's trainer refused the 12 the trigger had started it with: "need 24")."""
        return min(self.min_exemplars, self.quiet_min_exemplars) if self.quiet_s > 0 else self.min_exemplars
