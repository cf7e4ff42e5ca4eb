"""Configuration of the reasoning service: one frozen dataclass with working defaults."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class ReasoningConfig:
    rules_dir: str = ""  # "" = the shipped ontology/rules/
    ontology_path: str = ""  # "" = the shipped ontology/hanging.owl
    grown_ontology_dir: str = "var/ontology"  # where grown ontology versions are saved
    # accepted goals not yet finished (JSON, written atomically): a restarted reasoner takes
    # them up again from their start, so an acknowledged goal survives a crash; "" = keep none
    goal_journal: str = "var/goals/active.json"
    verify_iterations: int = 30  # iterations a goal waits for Support to be seen, per view
    settle_iterations: int = 8  # iterations after a release that are not judged (it swings)
    check_iterations: int = 30  # iterations a check/learn goal waits for an answer
    always_query_objects: bool = True  # ask perception for object detections every iteration
    # forget an object not reported for this many iterations (track ids are never reused)
    forget_after_iterations: int = 300
    # a functional-part concept is made once a Support of its class pair has had its part
    # classified (axiom 17) this many iterations running: live, a mug hanging by a wall was
    # believed held up by the wall for one iteration, and MugSuppByWall (no exemplar) was made
    concept_after_iterations: int = 3
    # how far the head stands from what a hang or unhook goal looks at (its part must be a few
    # pixels thick at 320x240: at 0.6 m an old part head found it on 11 of 17 views with a
    # handle in sight, at 0.4 m on 13 of 19)
    goal_look_m: float = 0.45

    def __post_init__(self) -> None:
        if self.verify_iterations < 1 or self.check_iterations < 1:
            raise ValueError("verify_iterations and check_iterations must be >= 1")
        if self.concept_after_iterations < 1:
            raise ValueError("concept_after_iterations must be >= 1")
        if self.forget_after_iterations < 1:
            raise ValueError("forget_after_iterations must be >= 1")
        if not 0.2 <= self.goal_look_m <= 1.5:
            raise ValueError(f"goal_look_m must be within 0.2-1.5 m, got {self.goal_look_m}")
