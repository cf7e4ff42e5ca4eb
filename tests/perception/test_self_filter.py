"""The self filter: the robot's gripper is found from where it is (proprioception), not from
what the network says; a held mug under it and a thing in front of it stay theirs."""

import dataclasses

import numpy as np
import torch

from hanging.schema import Pose, RobotDescription
from services.perception.config import PerceptionConfig
from services.perception.core import Perception
from services.perception.segmentation import SegModel
from services.perception.self_filter import self_mask

GRIPPER = (0.04, 0.08, 0.04)


def _scene(caster):
    """A gripper holding a mug from above, a post in front hiding part of both."""
    caster.width, caster.height, caster.f = 320, 240, 277.0
    centre = np.array([0.0, 0.0, 0.52])
    half = np.array(GRIPPER) / 2
    gripper = caster.Box(centre - half, centre + half, seed=1)
    mug = caster.Box(np.array([-0.045, -0.045, 0.4]), np.array([0.045, 0.045, 0.5]), seed=2)
    post = caster.Box(np.array([0.2, -0.01, 0.3]), np.array([0.22, 0.01, 0.7]), seed=3)
    frame, labels = caster.render(caster.look_at((0.7, 0.1, 0.75), (0.0, 0.0, 0.48)), [gripper, mug, post])
    return frame, labels, Pose(tuple(centre))


def test_the_gripper_is_its_box_and_what_is_under_or_in_front_of_it_is_not(caster):
    frame, labels, pose = _scene(caster)
    found = self_mask(frame.depth, frame.intrinsics, frame.camera_pose, pose, GRIPPER, margin_m=0.004)
    gripper, mug, post = labels == 2, labels == 3, labels == 4
    assert gripper.sum() > 300 and (post & (np.roll(gripper, 1, 1) | np.roll(gripper, -1, 1))).any()  # partly hidden
    assert (found & gripper).sum() == gripper.sum()
    assert not (found & post).any()
    # what the margin takes of the mug: its rim's top, right under the gripper (a sliver)
    assert (found & mug).sum() <= 0.05 * mug.sum()
    # somewhere else the gripper is not there
    away = Pose((0.0, 0.4, 0.52))
    assert not self_mask(frame.depth, frame.intrinsics, frame.camera_pose, away, GRIPPER).any()


class AllMugNet(torch.nn.Module):
    """The network's mistake the filter is for: everything a mug."""

    base, in_channels, arch = 4, 4, "unet3"

    def forward(self, x):
        out = torch.zeros(x.shape[0], 4, x.shape[2], x.shape[3])
        out[:, 2] = 5.0
        return out


def test_perception_gives_the_gripper_its_pixels_when_it_knows_the_robot(caster):
    frame, labels, pose = _scene(caster)
    model = SegModel(AllMugNet(), ("background", "Floor", "Mug", "Gripper"), (320, 240))
    robot = RobotDescription((0.0, 0.0, 0.0), 1.0, gripper_size=GRIPPER)
    held = dataclasses.replace(frame, gripper_pose=pose)
    gripper_idx = model.classes.index("Gripper")
    knowing = Perception(model, PerceptionConfig(), robot)
    assert (model.predict(frame.rgb, frame.depth, known=knowing.known_pixels(held)) == gripper_idx).sum() \
        >= (labels == 2).sum()
    # without the robot's shape, the frame's pose, or with the filter off: the network's say
    for p, f in ((Perception(model, PerceptionConfig()), held), (knowing, frame),
                 (Perception(model, PerceptionConfig(self_filter_margin_m=0.0), robot), held)):
        assert p.known_pixels(f) is None


class GripperHereMugThereNet(torch.nn.Module):
    """A network that calls the left half of the picture Gripper (Mug its second choice) and
    the rest Floor."""

    base, in_channels, arch = 4, 4, "unet3"

    def forward(self, x):
        out = torch.zeros(x.shape[0], 4, x.shape[2], x.shape[3])
        w = x.shape[3]
        out[:, 3, :, : w // 2] = 5.0
        out[:, 2, :, : w // 2] = 3.0
        out[:, 1, :, w // 2:] = 5.0
        return out


def test_where_the_robot_says_its_gripper_is_not_the_network_s_gripper_is_its_next_choice(caster):
    frame, labels, pose = _scene(caster)
    model = SegModel(GripperHereMugThereNet(), ("background", "Floor", "Mug", "Gripper"), (320, 240))
    known = np.zeros(frame.depth.shape, bool)
    known[100:120, 10:40] = True  # the gripper is here, in the half the network calls Gripper...
    known[100:120, 200:230] = True  # ... and here, where it says Floor
    out = model.predict(frame.rgb, frame.depth, known={"Gripper": known})
    gripper, mug, floor = (model.classes.index(c) for c in ("Gripper", "Mug", "Floor"))
    assert np.array_equal(out == gripper, known)
    left = np.zeros_like(known)
    left[:, :160] = True
    assert np.all(out[left & ~known] == mug)  # the network's second choice
    assert np.all(out[~left & ~known] == floor)
    # told nothing, the network's say stands
    assert np.all(model.predict(frame.rgb, frame.depth)[left] == gripper)
