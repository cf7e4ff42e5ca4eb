"""Registry: every key of the system, its message type, who publishes it, who reads it.

docs/keyspace.md is generated from this table (``python tools/gen_keyspace.py``); a test
checks the document is current.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from . import keys
from . import schema as s


@dataclass(frozen=True, slots=True)
class Subject:
    build: Callable[..., str]
    message: type
    # "stream" | "latest-only stream" | "latched stream" (each message repeated every few
    # seconds, so a reader that was restarting when it first went out still gets it) |
    # "request/reply" | "state"
    kind: str
    writer: str
    readers: str
    reply: type | None = None
    note: str = ""


SUBJECTS: tuple[Subject, ...] = (
    Subject(keys.frames, s.Frame, "latest-only stream", "sim", "perception, part_learning, pose_solver",
            note="15 Hz default; DROP congestion control: a slow reader gets the newest"),
    Subject(keys.ground_truth, s.GroundTruthFrame, "latest-only stream", "sim",
            "training-label generation and evaluation only (never the agent)"),
    Subject(keys.ground_truth_eval, s.GroundTruthQuery, "request/reply", "sim",
            "evaluation only (demo report, benchmarks)", reply=s.GroundTruthReport),
    Subject(keys.robot_description, s.RobotDescription, "state", "sim", "perception, pose_solver, reasoning",
            note="1 Hz: base, reach and working heights of the gripper; whether it is closed; its shape (proprioception)"),
    Subject(keys.sim_action, s.Action, "request/reply", "reasoning", "sim", reply=s.ActionResult),
    Subject(keys.queries, s.QuerySet, "stream", "reasoning", "perception",
            note="a new set replaces the previous one"),
    Subject(keys.triples, s.TripleBatch, "stream", "perception", "reasoning"),
    Subject(keys.masks, s.MaskSet, "stream", "perception", "reasoning, part_learning, pose_solver"),
    Subject(keys.beliefs, s.BeliefState, "state", "reasoning", "hang spy, demo, part_learning"),
    Subject(keys.goals, s.Goal, "request/reply", "demo, users", "reasoning", reply=s.GoalStatus),
    Subject(keys.why, s.WhyQuery, "request/reply", "reasoning", "hang why", reply=s.WhyReply),
    Subject(keys.goal_status, s.GoalStatus, "stream", "reasoning", "demo, users"),
    Subject(keys.concepts, s.ConceptEvent, "latched stream", "reasoning", "part_learning, demo"),
    Subject(keys.models, s.ModelAnnouncement, "latched stream", "part_learning", "perception, demo"),
    Subject(lambda robot: keys.progress(robot, "part_learning"), s.Progress, "stream",
            "part_learning", "demo, hang spy"),
    Subject(keys.solve, s.SolveRequest, "request/reply", "reasoning, users", "pose_solver",
            reply=s.SolveReply),
    Subject(lambda robot: keys.status(robot, "sim", "main"), s.ServiceStatus, "state",
            "every service (1 Hz, also answers GET)", "supervisor, hang status",
            note="one per service instance: <service>/state/status/<instance>"),
)


def type_for_key(key: str) -> type | None:
    """The message type registered for a concrete key, or None."""
    try:
        parsed = keys.parse_data_key(key)
    except ValueError:
        return None
    for sub in SUBJECTS:
        k = keys.parse_data_key(sub.build("x"))
        if (k.service, k.kind, k.subject) == (parsed.service, parsed.kind, parsed.subject):
            return sub.message
    return None
