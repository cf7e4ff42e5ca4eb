"""One deterministic example of every registered wire type (used by codec and fuzz tests)."""

import numpy as np

from hanging import schema as s

POSE = s.Pose((0.1, 0.2, 0.3), (1.0, 0.0, 0.0, 0.0))
K = s.CameraIntrinsics(4, 3, 2.0, 2.0, 2.0, 1.5)
RGB = np.arange(36, dtype=np.uint8).reshape(3, 4, 3)
DEPTH = np.full((3, 4), 1.25, dtype=np.float32)
MASK = np.eye(3, 4, dtype=bool)
FRAME = s.Frame(7, 0.5, "head_cam", RGB, DEPTH, K, POSE)
TRIPLE = s.Triple("contacts", "mug_1", "hook_1")


def examples():
    return {
        "Pose": POSE,
        "CameraIntrinsics": K,
        "Frame": FRAME,
        "GroundTruthFrame": s.GroundTruthFrame(7, 0.5, "head_cam", np.ones((3, 4), np.int32),
                                               ("mug_1",), ("Mug",), np.zeros((3, 4), np.uint8),
                                               (POSE,)),
        "Triple": TRIPLE,
        "Query": s.Query("contact", "mug_1", ""),
        "QuerySet": s.QuerySet(3, (s.Query("contact", "mug_1"),
                                   s.Query("relative_movement", "mug_1", "floor"))),
        "TripleBatch": s.TripleBatch(7, 0.5, 3, (TRIPLE, s.Triple("moves_down", "mug_1", "", True)),
                                     ("note",)),
        "ObjectMask": s.ObjectMask("mug_1", "Mug", MASK, 0.9),
        "ContactMask": s.ContactMask("mug_1", "hook_1", MASK, MASK),
        "MaskSet": s.MaskSet(7, 0.5, (s.ObjectMask("mug_1", "Mug", MASK),),
                             (s.ContactMask("mug_1", "hook_1", MASK, MASK),)),
        "Situation": s.Situation("support(mug_1,hook_1)", "Support",
                                 (("Supportee", "mug_1"), ("Supporter", "hook_1")), 2),
        "BeliefState": s.BeliefState(3, 0.5, (s.Situation("contact(mug_1,hook_1)", "Contact",
                                                          (("Participant", "mug_1"),)),), ("a(b)",)),
        "Goal": s.Goal("g1", "hang", ("mug_3", "hook_1")),
        "GoalStatus": s.GoalStatus("g1", "active", "placing"),
        "Action": s.Action("a1", "place", "mug_1", POSE, (("settle_s", 1.0),)),
        "ActionResult": s.ActionResult("a1", True, "", 1.5),
        "SolveRequest": s.SolveRequest("r1", "hang", "mug_1", "hook_1", "part", (FRAME,), (), 4, 1.0),
        "RobotDescription": s.RobotDescription((0.0, 0.0, 0.0), 1.8, 0.0, 2.5),
        "PoseCandidate": s.PoseCandidate(POSE, 0.8, (("contact", 0.002),), (POSE,)),
        "SolveReply": s.SolveReply("r1", True, (s.PoseCandidate(POSE, 0.8),), "", "", 12, 0.3),
        "ModelAnnouncement": s.ModelAnnouncement(2, "var/models/seg-v0002", ("Mug", "Hook"),
                                                 (("iou_Mug", 0.9),)),
        "ConceptEvent": s.ConceptEvent("MugSuppByHook", "Mug", "Hook", "Mug and ...", 3, "x.owl"),
        "Progress": s.Progress("train", 3, 10, "loss 0.5", (("loss", 0.5),)),
        "ServiceStatus": s.ServiceStatus("sim", "main", 42, 1.5, 10, 9, 1, "bad", (("x", 1.0),)),
        "WhyQuery": s.WhyQuery("support mug_1 hook_1"),
        "WhyReply": s.WhyReply("because", 3),
        "GroundTruthQuery": s.GroundTruthQuery("mug_1", "hook_1"),
        "GroundTruthReport": s.GroundTruthReport("mug_1", "hook_1", True, False, True, True, True, POSE),
    }
