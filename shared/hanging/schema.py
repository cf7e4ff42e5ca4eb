"""Every wire message of hanging-around, as frozen dataclasses.

Units and conventions, stated once for the whole project:

* lengths in metres, times in seconds (``stamp`` is simulation time in seconds; envelope
  stamps are wall-clock nanoseconds), velocities in m/s;
* poses are ``Pose(position=(x, y, z), orientation=(w, x, y, z))`` - quaternions are
  **wxyz** (SAPIEN's order), world frame is z-up, the floor is the plane z = 0;
* a camera pose is camera-to-world in the **OpenCV optical convention** (x right, y down,
  z forward); ``depth`` is the z-distance along the optical axis in metres, 0 where nothing
  was hit;
* images are row-major ``(height, width[, channels])`` numpy arrays; RGB is uint8;
* object ids are snake_case ``<class>_<n>`` strings (``mug_1``); ``""`` means "blank".

Nothing else in the project defines wire types. ``hanging.codec`` encodes and decodes them;
adding a type here and to ``MESSAGE_TYPES`` registers it. A field added with a default is
read from older senders (it takes the default); an older build refuses messages that carry
it (unknown fields are malformed), so one deployment runs one build, and a change that old
builds must read is a new ``SCHEMA_VERSION``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

SCHEMA_VERSION = 1

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]


@dataclass(frozen=True, slots=True)
class Pose:
    position: Vec3 = (0.0, 0.0, 0.0)
    orientation: Quat = (1.0, 0.0, 0.0, 0.0)  # wxyz


@dataclass(frozen=True, slots=True)
class CameraIntrinsics:
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float


@dataclass(frozen=True, slots=True, eq=False)
class Frame:
    """One RGB-D camera frame, what the agent sees."""

    frame_id: int
    stamp: float
    camera: str
    rgb: np.ndarray  # (H, W, 3) uint8
    depth: np.ndarray  # (H, W) float32, metres, 0 = no return
    intrinsics: CameraIntrinsics
    camera_pose: Pose  # camera-to-world, OpenCV optical axes
    # where the robot's gripper was (proprioception, like camera_pose; None: not reported):
    # perception's self filter (perception/self_filter.py)
    gripper_pose: Pose | None = None


@dataclass(frozen=True, slots=True, eq=False)
class GroundTruthFrame:
    """Simulation ground truth for one Frame: training labels and evaluation only."""

    frame_id: int
    stamp: float
    camera: str
    instance: np.ndarray  # (H, W) int32, 0 = background, else index into object_ids
    object_ids: tuple[str, ...]  # object_ids[i - 1] is the object of instance value i
    object_classes: tuple[str, ...]
    part: np.ndarray  # (H, W) uint8, 0 = none, 1 = mug handle (evaluation only)
    object_poses: tuple[Pose, ...]
    hooked: tuple[str, ...] = ()  # mugs a hook passes through the handle of (evaluation only)


@dataclass(frozen=True, slots=True)
class Triple:
    """A qualitative statement ``(p s o)`` or ``(-p s o)``."""

    predicate: str  # e.g. "contacts", "approaches", "departs", "stillness", "moves_down"
    subject: str
    object: str = ""
    negated: bool = False

    def text(self) -> str:
        sign = "-" if self.negated else ""
        return f"{sign}{self.predicate} {self.subject} {self.object}".strip()


@dataclass(frozen=True, slots=True)
class Query:
    """A perception query ``(p, s, o)``; ``object == ""`` asks about all objects."""

    predicate: str  # "contact" | "relative_movement" | "objects"
    subject: str
    object: str = ""


@dataclass(frozen=True, slots=True)
class QuerySet:
    """The whole query set of one reasoning iteration; it replaces the previous set."""

    iteration: int
    queries: tuple[Query, ...] = ()


@dataclass(frozen=True, slots=True)
class TripleBatch:
    frame_id: int
    stamp: float
    iteration: int  # the QuerySet iteration these triples answer
    triples: tuple[Triple, ...] = ()
    notes: tuple[str, ...] = ()
    # what this frame cost perception, ms per stage ("network", "flow", "contact", "parts",
    # "total"): timing travels with the data, so any listener gets every frame's, not a sample
    stage_ms: tuple[tuple[str, float], ...] = ()


@dataclass(frozen=True, slots=True, eq=False)
class ObjectMask:
    object_id: str
    class_name: str
    mask: np.ndarray  # (H, W) bool
    score: float = 1.0
    position: Vec3 | None = None  # world point of the object seen (median of its pixels), m


@dataclass(frozen=True, slots=True, eq=False)
class ContactMask:
    """Pixels of each object of a pair that lie near where the two touch."""

    subject: str
    object: str
    subject_mask: np.ndarray  # (H, W) bool
    object_mask: np.ndarray  # (H, W) bool


@dataclass(frozen=True, slots=True, eq=False)
class MaskSet:
    frame_id: int
    stamp: float
    objects: tuple[ObjectMask, ...] = ()
    contacts: tuple[ContactMask, ...] = ()


@dataclass(frozen=True, slots=True)
class Situation:
    """A reified image-schematic situation in the belief state."""

    situation_id: str  # stable while it holds, e.g. "support(mug_1,hook_2)"
    schema: str  # ontology class name: Contact, Support, Movement, Transportation, ...
    roles: tuple[tuple[str, str], ...]  # (role name, participant), e.g. ("Supportee", "mug_1")
    since_iteration: int = 0


@dataclass(frozen=True, slots=True)
class BeliefState:
    iteration: int
    stamp: float
    situations: tuple[Situation, ...] = ()
    facts: tuple[str, ...] = ()  # other believed atoms, in their rule syntax
    stage_ms: tuple[tuple[str, float], ...] = ()  # what this iteration cost, ms ("step")


@dataclass(frozen=True, slots=True)
class Goal:
    """A goal given to the reasoner, e.g. Goal("hang", ("mug_3", "hook_1"))."""

    goal_id: str
    kind: str  # "check_support" | "learn_support" | "hang" | "unhook" | "look"
    args: tuple[str, ...] = ()


@dataclass(frozen=True, slots=True)
class GoalStatus:
    goal_id: str
    state: str  # "active" | "succeeded" | "failed"
    detail: str = ""
    object_id: str = ""  # what the goal acts on, as perception names it now (may change)


@dataclass(frozen=True, slots=True)
class Action:
    """A command to the simulation; the reply is an ActionResult."""

    action_id: str
    kind: str  # move_camera | look_at | pick | place | carry | push | reset | step | release
    object_id: str = ""
    pose: Pose | None = None
    params: tuple[tuple[str, float], ...] = ()


@dataclass(frozen=True, slots=True)
class ActionResult:
    action_id: str
    ok: bool
    reason: str = ""
    stamp: float = 0.0


@dataclass(frozen=True, slots=True, eq=False)
class SolveRequest:
    """Ask the pose solver for poses of ``object_id`` supported by ``supporter_id``."""

    request_id: str
    goal: str  # "hang" | "set_down"
    object_id: str
    supporter_id: str
    mode: str = "part"  # "part" | "whole"
    frames: tuple[Frame, ...] = ()
    masks: tuple[MaskSet, ...] = ()
    max_candidates: int = 8
    # the whole request (clouds from views, then the search); the solver's own cap may be lower
    time_limit_s: float = 5.0
    # the object's current pose estimate (where the agent last put it); candidate poses are
    # rigid transforms of the observed object expressed for this frame. None: the frame at the
    # object cloud's centroid with world axes.
    object_pose: Pose | None = None


@dataclass(frozen=True, slots=True)
class RobotDescription:
    """Where the robot's gripper can go, and whether it is closed now (the simulation
    publishes its robot's, 1 Hz): the pose solver keeps candidates and their paths inside the
    reach instead of leaving the robot to refuse; the reasoner knows its gripper is open
    without seeing it (proprioception, not a fact about the world)."""

    base: Vec3  # world position the reach is measured from
    reach_m: float  # the gripper (and what it holds) within this distance of the base
    min_z: float = 0.0  # world heights the gripper can work at
    max_z: float = 2.5
    gripper_closed: bool | None = None  # None: not reported
    # how the robot grasps: from above, its gripper's centre this far above the object's top,
    # over the object's centre (where reach is checked in the sim)
    grasp_above_m: float = 0.0
    home: Pose | None = None  # where the gripper rests when it has nothing to do
    # the gripper's own shape: a box this size (m, its own axes) centred on its pose (None: not
    # reported); perception's self filter marks its pixels with it
    gripper_size: Vec3 | None = None


@dataclass(frozen=True, slots=True)
class PoseCandidate:
    pose: Pose  # target world pose of the object's frame
    score: float
    margins: tuple[tuple[str, float], ...] = ()  # constraint name -> margin (m, > 0 is met)
    approach: tuple[Pose, ...] = ()  # waypoints before the target (lift/thread path)


@dataclass(frozen=True, slots=True)
class SolveReply:
    request_id: str
    ok: bool
    candidates: tuple[PoseCandidate, ...] = ()
    failing_constraint: str = ""
    reason: str = ""
    evaluated: int = 0
    solve_s: float = 0.0


@dataclass(frozen=True, slots=True)
class ModelAnnouncement:
    """A new segmentation model version is complete on disk and ready to load."""

    version: int
    path: str
    classes: tuple[str, ...]
    metrics: tuple[tuple[str, float], ...] = ()


@dataclass(frozen=True, slots=True)
class ConceptEvent:
    """A new functional-part concept was created (or its exemplar count changed)."""

    concept: str  # e.g. "MugSuppByHook"
    supportee_class: str
    supporter_class: str
    definition: str  # Manchester-syntax class expression
    exemplars: int = 0
    ontology_path: str = ""


@dataclass(frozen=True, slots=True)
class Progress:
    task: str  # e.g. "train:MugSuppByHook"
    done: int
    total: int
    message: str = ""
    metrics: tuple[tuple[str, float], ...] = ()


@dataclass(frozen=True, slots=True)
class ServiceStatus:
    service: str
    instance: str
    pid: int
    uptime_s: float
    received: int = 0
    published: int = 0
    decode_errors: int = 0
    last_error: str = ""
    counters: tuple[tuple[str, float], ...] = field(default_factory=tuple)


@dataclass(frozen=True, slots=True)
class GroundTruthQuery:
    """Evaluation only: ask the simulation how an object really rests."""

    object_id: str
    supporter_id: str = ""


@dataclass(frozen=True, slots=True)
class GroundTruthReport:
    """Evaluation only: the simulation's truth about one object (never read by the agent)."""

    object_id: str
    supporter_id: str
    known: bool  # False: unknown object ids (see reason)
    on_floor: bool = False
    at_rest: bool = False
    touching: bool = False  # touches the supporter
    hooked: bool = False  # the supporter passes through the object's handle opening
    pose: Pose = Pose()
    reason: str = ""


@dataclass(frozen=True, slots=True)
class WhyQuery:
    """Ask the reasoner where a belief came from, e.g. "support mug_1 hook_1"."""

    text: str


@dataclass(frozen=True, slots=True)
class WhyReply:
    text: str
    iteration: int = 0


MESSAGE_TYPES: dict[str, type] = {
    cls.__name__: cls
    for cls in (
        Pose,
        CameraIntrinsics,
        Frame,
        GroundTruthFrame,
        Triple,
        Query,
        QuerySet,
        TripleBatch,
        ObjectMask,
        ContactMask,
        MaskSet,
        Situation,
        BeliefState,
        Goal,
        GoalStatus,
        Action,
        ActionResult,
        SolveRequest,
        RobotDescription,
        PoseCandidate,
        SolveReply,
        ModelAnnouncement,
        ConceptEvent,
        Progress,
        ServiceStatus,
        GroundTruthQuery,
        GroundTruthReport,
        WhyQuery,
        WhyReply,
    )
}
