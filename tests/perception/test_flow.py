import numpy as np
import pytest

from services.perception.flow import (
    FlowView,
    classify_relative,
    moves_down,
    object_motion,
    to_gray,
)


def view(frame):
    return FlowView(to_gray(frame.rgb), frame.depth, frame.intrinsics, frame.camera_pose, frame.stamp)


def box_at(caster, x, y=0.0, z=0.0, seed=1, size=0.14):
    return caster.Box(np.array([x, y, z]), np.array([x + size, y + size, z + size]), seed)


def measure(caster, pose0, pose1, box0, box1, dt):
    f0, l0 = caster.render(pose0, [box0], stamp=10.0)
    f1, l1 = caster.render(pose1, [box1], stamp=10.0 + dt)
    return object_motion(view(f0), view(f1), l0 == 2, l1 == 2)


@pytest.mark.parametrize("dt", [0.1, 1 / 30])
def test_translated_texture_speed_is_in_metres_per_second_at_any_frame_rate(caster, dt):
    pose = caster.look_at((0.0, -1.0, 0.6), (0.0, 0.0, 0.05))
    speed = 0.20  # m/s along world x
    m = measure(caster, pose, pose, box_at(caster, -0.07), box_at(caster, -0.07 + speed * dt), dt)
    assert m is not None and m.tracked >= 10
    assert m.velocity[0] == pytest.approx(speed, abs=0.03)
    assert abs(m.velocity[1]) < 0.03 and abs(m.velocity[2]) < 0.03


def test_static_object_reads_still_while_the_camera_moves(caster):
    pose0 = caster.look_at((0.0, -1.0, 0.6), (0.0, 0.0, 0.05))
    pose1 = caster.look_at((0.04, -0.98, 0.62), (0.04, 0.0, 0.07))  # camera moved ~5 cm
    box = box_at(caster, -0.07)
    m = measure(caster, pose0, pose1, box, box, 0.1)
    assert m is not None
    assert np.linalg.norm(m.velocity) < 0.05  # the image moved ~6 px, the box did not
    # and the box did move in the image
    _, l0 = caster.render(pose0, [box])
    _, l1 = caster.render(pose1, [box])
    shift = np.mean(np.nonzero(l1 == 2)[1]) - np.mean(np.nonzero(l0 == 2)[1])
    assert abs(shift) > 3


def test_falling_object_moves_down_and_resting_one_does_not(caster):
    pose = caster.look_at((0.0, -1.0, 0.6), (0.0, 0.0, 0.05))
    falling = measure(caster, pose, pose, box_at(caster, -0.07, z=0.30),
                      box_at(caster, -0.07, z=0.27), 0.1)
    resting = measure(caster, pose, pose, box_at(caster, -0.07), box_at(caster, -0.07), 0.1)
    assert falling.velocity[2] == pytest.approx(-0.3, abs=0.05)
    assert moves_down(falling) and not moves_down(resting)


def test_a_downward_reading_within_its_own_noise_is_not_moving_down():
    import numpy as np

    from services.perception.flow import ObjectMotion, still
    c = np.zeros(3)
    # 4 cm/s down on the median, but the tracked points scatter by far more than that
    noisy = ObjectMotion(np.array([0.0, 0.0, -0.04]), c, 5, velocity_se=np.array([0.0, 0.0, 0.03]))
    sure = ObjectMotion(np.array([0.0, 0.0, -0.04]), c, 40, velocity_se=np.array([0.0, 0.0, 0.005]))
    assert not moves_down(noisy) and moves_down(sure)
    assert still(ObjectMotion(np.array([0.01, 0.0, -0.01]), c, 20)) and not still(sure)


def test_two_boxes_approach_depart_stillness(caster):
    pose = caster.look_at((0.0, -1.1, 0.7), (0.0, 0.0, 0.05))
    dt = 0.1

    def pair_motion(dx_left, dx_right):
        left0, right0 = box_at(caster, -0.25, seed=1), box_at(caster, 0.11, seed=2)
        left1, right1 = box_at(caster, -0.25 + dx_left, seed=1), box_at(caster, 0.11 + dx_right, seed=2)
        f0, l0 = caster.render(pose, [left0, right0], stamp=0.0)
        f1, l1 = caster.render(pose, [left1, right1], stamp=dt)
        s = object_motion(view(f0), view(f1), l0 == 2, l1 == 2)
        o = object_motion(view(f0), view(f1), l0 == 3, l1 == 3)
        return classify_relative(s, o)

    assert pair_motion(0.0, -0.02)[0] == "approaches"  # right box comes at 0.2 m/s
    assert pair_motion(-0.01, 0.01)[0] == "departs"
    label, speed = pair_motion(0.01, 0.01)  # both move together: no relative movement
    assert label == "stillness" and abs(speed) < 0.03


def test_no_texture_or_no_time_gives_no_velocity(caster):
    pose = caster.look_at((0.0, -1.0, 0.6), (0.0, 0.0, 0.05))
    f0, l0 = caster.render(pose, [box_at(caster, -0.07)], stamp=1.0)
    assert object_motion(view(f0), view(f0), l0 == 2, l0 == 2) is None  # dt = 0
    flat = FlowView(np.full_like(f0.rgb[..., 0], 128), f0.depth, f0.intrinsics, f0.camera_pose, 1.0)
    flat2 = FlowView(flat.gray, f0.depth, f0.intrinsics, f0.camera_pose, 1.1)
    assert object_motion(flat, flat2, l0 == 2, l0 == 2) is None


@pytest.mark.parametrize("box", [(50, 90, 100, 140), (0, 30, 0, 40), (200, 240, 280, 320)])
def test_corners_on_the_mask_window_are_the_full_frame_corners(box):
    """Corners are searched on the mask's bounding box only (speed); at image borders too they
    must be exactly what a full-frame search inside the mask finds."""
    import cv2

    from services.perception.contact import erode
    from services.perception.flow import FlowParams, _corners

    rng = np.random.default_rng(0)
    gray = cv2.GaussianBlur(rng.integers(0, 255, (240, 320)).astype(np.uint8), (5, 5), 0)
    y0, y1, x0, x1 = box
    mask = np.zeros(gray.shape, bool)
    mask[y0:y1, x0:x1] = True
    seed = erode(mask, 1)
    p = FlowParams()
    full = cv2.goodFeaturesToTrack(gray, maxCorners=p.max_corners, qualityLevel=p.quality_level,
                                   minDistance=p.min_distance, blockSize=p.block_size,
                                   mask=seed.astype(np.uint8))
    roi = _corners(gray, seed, p)
    assert len(full) >= 10 and roi.shape == full.shape
    np.testing.assert_allclose(np.sort(roi.reshape(-1, 2), 0), np.sort(full.reshape(-1, 2), 0))


def test_centroid_of_a_large_mask_is_sampled_but_stays_the_median(caster, monkeypatch):
    from services.perception import flow

    pose = caster.look_at([-1.2, 0.2, 0.9], [0.3, 0.0, 0.0])
    frame, labels = caster.render(pose, [box_at(caster, 0.0)])
    floor = labels == 1
    assert floor.sum() > 4 * flow.CENTROID_MAX_PIXELS  # the sampled case
    sampled = flow.centroid(floor, view(frame))
    monkeypatch.setattr(flow, "CENTROID_MAX_PIXELS", 10**9)
    exact = flow.centroid(floor, view(frame))
    assert abs(exact[2]) < 1e-3  # the floor is z = 0
    assert np.linalg.norm(sampled - exact) < 0.01
