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
    # ... or first train with this many once no new one came for quiet_s (0: never)
    quiet_min_exemplars: int = 12
    quiet_s: float = 0.0
    max_exemplars_per_concept: int = 200
    part_radius_m: float = 0.025  # geodesic growth of the contact mask (labels.py)
    part_max_step_m: float = 0.008
    bearing_radius_m: float = 0.015  # labels.load_bearing: supporter points this close...
    bearing_cone_deg: float = 50.0  # ...and within this cone below a contact pixel
    min_part_px: int = 8  # smaller grown parts are not worth storing
    finetune_steps: int = 400  # part-head training steps (batch 16: 0.15 s each on one idle core)
    # torch threads of the training process. One: beside the running services (perception,
    # sim, reasoning busy on 2 cores) a step took 0.21-0.30 s on one thread and 0.7-3.7 s on
    # two, alternated in one process (OpenMP's threads wait for each other when one is
    # descheduled); live, 400 steps took 395 s on two. A machine with cores to spare: raise it.
    train_threads: int = 1
    dedup_bits: int = 12  # perceptual-hash distance under which two views are "the same"
    frame_memory: int = 60  # frames kept to pair with masks that arrive later
    train_concepts: tuple[str, ...] = ()  # only these concepts are trained; () = every one
    announce_s: float = 5.0  # the newest learned model is announced again this often (node.py)

    @property
    def least_exemplars(self) -> int:
        """The fewest exemplars a training may use: with the quiet trigger on, its minimum
        (a demo run's trainer refused the 12 the trigger had started it with: "need 24")."""
        return min(self.min_exemplars, self.quiet_min_exemplars) if self.quiet_s > 0 else self.min_exemplars
