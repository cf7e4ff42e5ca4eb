import numpy as np

from services.perception.parts import attach_parts, related, split_parts
from services.perception.tracker import TrackedObject

CLASSES = ("background", "Mug", "Hook", "MugSuppByHook")
PART_OF = {"MugSuppByHook": "Mug"}


def test_part_pixels_count_as_their_whole_and_become_a_part_object():
    labels = np.zeros((20, 20), np.int64)
    labels[5:15, 5:12] = 1  # mug body
    labels[7:12, 12:15] = 3  # its handle, learned part class
    labels[0:3, 17:20] = 3  # a stray part blob touching no mug
    relabelled, parts = split_parts(labels, CLASSES, PART_OF)
    assert (relabelled[7:12, 12:15] == 1).all()  # the mug keeps its handle
    mug = TrackedObject("mug_1", "Mug", relabelled == 1)
    objs = attach_parts({"mug_1": mug}, parts, PART_OF, min_px=4)
    assert [o.object_id for o in objs] == ["mug_1_mugsuppbyhook"]
    assert objs[0].class_name == "MugSuppByHook"
    assert objs[0].mask[7:12, 12:15].all() and not objs[0].mask[0:3, 17:20].any()


def test_models_without_parts_are_untouched():
    labels = np.ones((4, 4), np.int64)
    out, parts = split_parts(labels, CLASSES, {})
    assert out is labels and parts == {}


def test_part_and_whole_are_related():
    assert related("mug_1", "mug_1_mugsuppbyhook") and related("mug_1_mugsuppbyhook", "mug_1")
    assert not related("mug_1", "mug_12") and not related("mug_1", "hook_1")


# --- cutting a learned part to the protrusion it lies on -----------------------------------
from hanging.schema import CameraIntrinsics, Pose  # noqa: E402
from services.perception.parts import cut_to_protrusion  # noqa: E402

K = CameraIntrinsics(320, 240, 300.0, 300.0, 160.0, 120.0)
# camera at the origin looking along world +y (OpenCV axes: x right, y down = world -z)
LOOK_Y = Pose((0.0, 0.0, 0.0), (0.70710678, -0.70710678, 0.0, 0.0))


def _mug_picture(radius=0.04, handle=True):
    """Depth of an upright cylinder (axis at y = 0.5 m) with a slab sticking out on its right,
    ray-cast; the whole's mask and the slab's (the handle's) pixels."""
    u, v = np.meshgrid(np.arange(320.0), np.arange(240.0))
    dx, dz = (u - 160) / 300, -(v - 120) / 300  # world direction per unit of depth (y = 1)
    # cylinder x^2 + (y - 0.5)^2 = r^2 along the ray (t dx, t, t dz)
    a, b, c = dx**2 + 1, -1.0, 0.25 - radius**2
    disc = b * b - 4 * a * c
    t_cyl = np.where(disc >= 0, (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a), np.inf)
    with np.errstate(invalid="ignore"):  # inf * 0 on the middle row
        t_cyl[np.abs(t_cyl * dz) > 0.05] = np.inf
    t_box = np.full(u.shape, np.inf)
    if handle:  # x in [r, r + 0.03], y in [0.49, 0.51], z in [-0.03, 0.03]
        lo, hi = np.array([radius, 0.49, -0.03]), np.array([radius + 0.03, 0.51, 0.03])
        d = np.stack([dx, np.ones_like(dx), dz], -1)
        with np.errstate(divide="ignore", invalid="ignore"):
            t1, t2 = lo / d, hi / d
        near = np.nanmax(np.minimum(t1, t2), -1)
        far = np.nanmin(np.maximum(t1, t2), -1)
        t_box = np.where((far >= near) & (near > 0), near, np.inf)
    t = np.minimum(t_cyl, t_box)
    depth = np.where(np.isfinite(t), t, 0.0).astype(np.float32)
    return depth, depth > 0, (t_box < t_cyl) & np.isfinite(t_box)


def test_a_part_on_the_handle_grows_to_it_and_loses_the_wall_around_it():
    depth, whole, handle = _mug_picture()
    assert handle.sum() > 100
    ys, xs = np.nonzero(handle)
    part = np.zeros_like(whole)
    part[ys[:15], xs[:15]] = True  # the head found a patch of the handle...
    wall = whole & ~handle
    wy, wx = np.nonzero(wall)
    part[wy[::7], wx[::7]] = True  # ... and marked the wall all over
    cut, fit = cut_to_protrusion(part, whole, depth, K, LOOK_Y)
    # most of the slab (not the pixels within two voxels of the wall), hardly any wall
    assert (cut & handle).sum() >= max(0.6 * handle.sum(), 10 * 15)
    assert (cut & wall).sum() <= 0.05 * handle.sum()
    # the next frame, the mug where it was: the same cut from the fit kept
    again, fit2 = cut_to_protrusion(part, whole, depth, K, LOOK_Y, known=fit)
    assert fit2 is fit and (again == cut).all()
    # a fit of a mug somewhere else is not used
    moved = type(fit)(fit.origin + 0.3, fit.axis, fit.centre + 0.3)
    assert cut_to_protrusion(part, whole, depth, K, LOOK_Y, known=moved)[1] is not moved


def test_a_part_on_the_wall_alone_is_no_part():
    depth, whole, handle = _mug_picture()
    part = whole & ~handle
    part[:, :150] = False
    assert part.sum() > 100
    assert not cut_to_protrusion(part, whole, depth, K, LOOK_Y)[0].any()
    # where every pixel off the body's slices sticks out, a few of the rim below its lowest
    assert cut_to_protrusion(part, whole, depth, K, LOOK_Y, nearest_wall=False)[0].sum() <= 0.02 * part.sum()


def test_a_whole_that_is_not_turned_keeps_the_part_as_found():
    depth = np.full((240, 320), 0.5, np.float32)  # a flat board facing the camera
    whole = np.zeros((240, 320), bool)
    whole[60:180, 80:240] = True
    part = np.zeros_like(whole)
    part[100:120, 100:130] = True
    cut, fit = cut_to_protrusion(part, whole, depth, K, LOOK_Y)
    assert (cut == part).all() and fit.axis is None


def _cup_from_above(down_deg=45.0, r_out=0.04, r_in=0.035, height=0.1, floor=0.01):
    """An open upright cup (axis world z through (0, 0.35), base at z = -0.40) with a slab
    sticking out on its right, ray-cast from a camera at the origin looking ``down_deg``
    below the horizon: its inside shows through the opening. Returns depth, the whole's
    mask, the slab's pixels, the inside's pixels and the camera's pose."""
    th = -np.radians(90.0 + down_deg)  # about world x: camera z (forward) to (0, cos, -sin)
    pose = Pose((0.0, 0.0, 0.0), (float(np.cos(th / 2)), float(np.sin(th / 2)), 0.0, 0.0))
    c, s = np.cos(th), np.sin(th)
    rot = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    u, v = np.meshgrid(np.arange(320.0), np.arange(240.0))
    d = np.stack([(u - K.cx) / K.fx, (v - K.cy) / K.fy, np.ones_like(u)], -1) @ rot.T
    cy, zb = 0.35, -0.40
    zt = zb + height
    dx, dy, dz = d[..., 0], d[..., 1], d[..., 2]

    def cylinder(radius):  # the two ray parameters where the ray meets the infinite cylinder
        a, b, cc = dx**2 + dy**2, -2 * cy * dy, cy**2 - radius**2
        disc = np.maximum(b * b - 4 * a * cc, 0)
        ok = b * b - 4 * a * cc >= 0
        return np.where(ok, (-b - np.sqrt(disc)) / (2 * a), np.inf), np.where(ok, (-b + np.sqrt(disc)) / (2 * a), np.inf)

    def radius_at(t):
        return np.hypot(t * dx, t * dy - cy)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        outer = cylinder(r_out)[0]
        outer = np.where((outer * dz >= zb) & (outer * dz <= zt), outer, np.inf)
        t_top, t_floor = zt / dz, (zb + floor) / dz
        rim = np.where((radius_at(t_top) >= r_in) & (radius_at(t_top) <= r_out), t_top, np.inf)
        opening = radius_at(t_top) < r_in
        inner_far = cylinder(r_in)[1]
        inner = np.where(opening & (inner_far * dz >= zb + floor) & (inner_far * dz <= zt), inner_far, np.inf)
        inner = np.where(opening & ~np.isfinite(inner) & (radius_at(t_floor) < r_in), t_floor, inner)
        lo, hi = np.array([r_out, cy - 0.01, zb + 0.02]), np.array([r_out + 0.03, cy + 0.01, zt - 0.02])
        t1, t2 = lo / d, hi / d
        near, far = np.nanmax(np.minimum(t1, t2), -1), np.nanmin(np.maximum(t1, t2), -1)
        slab = np.where((far >= near) & (near > 0), near, np.inf)
    t = np.minimum.reduce([outer, rim, inner, slab])
    # depth is along the camera's z, and the camera-frame ray has z = 1: t is the depth
    depth = np.where(np.isfinite(t), t, 0.0).astype(np.float32)
    whole = depth > 0
    return depth, whole, whole & (slab <= t), whole & (inner <= t), pose


def test_a_cup_seen_from_above_is_still_a_body_seen_from_outside():
    # Its inside, through the opening, is farther from the eye than its axis: the fit must
    # not be refused for that (held-out mugs standing on the floor: the head's marks on
    # their bodies then stood)
    depth, whole, handle, inside, pose = _cup_from_above()
    assert handle.sum() > 60 and inside.sum() > 0.15 * whole.sum()
    wall = whole & ~handle & ~inside
    part = np.zeros_like(whole)
    ys, xs = np.nonzero(handle)
    part[ys[:15], xs[:15]] = True
    wy, wx = np.nonzero(wall)
    part[wy[::5], wx[::5]] = True  # the head marked the body all over
    cut, fit = cut_to_protrusion(part, whole, depth, K, pose)
    assert fit is not None and fit.axis is not None
    assert abs(fit.axis[2]) > 0.95  # upright
    assert (cut & wall).sum() <= 0.05 * (part & wall).sum()
    assert (cut & handle).sum() >= 15


def test_the_rim_of_a_cup_seen_from_above_is_no_protrusion():
    # The head marked the rim and the top of the wall (a ring, all edge, like a handle), and
    # the body is fitted without what it marked: the ring then lies above the body's last
    # slice, at the wall's radius. Only what lies further out than the nearest slice sticks
    # out.
    depth, whole, handle, inside, pose = _cup_from_above(down_deg=60.0)
    th = -np.radians(150.0)
    c, s = np.cos(th), np.sin(th)
    u, v = np.meshgrid(np.arange(320.0), np.arange(240.0))
    d = np.stack([(u - K.cx) / K.fx, (v - K.cy) / K.fy, np.ones_like(u)], -1) @ np.array(
        [[1, 0, 0], [0, c, -s], [0, s, c]]).T
    z = depth * d[..., 2]  # world height of each pixel (camera at the origin)
    rim = whole & ~handle & (z > -0.40 + 0.1 - 0.015)
    assert rim.sum() > 100
    old, _ = cut_to_protrusion(rim, whole, depth, K, pose, nearest_wall=False)
    assert (old & rim).sum() > 0.5 * rim.sum()  # every pixel above the body stuck out
    cut, fit = cut_to_protrusion(rim, whole, depth, K, pose)
    assert fit.axis is not None and abs(fit.axis[2]) > 0.95  # upright
    assert (cut & rim).sum() <= 0.05 * rim.sum()


# --- what is seen through a part ----------------------------------------------------------
from services.perception.depth_split import without_seen_through  # noqa: E402


def _handle_frame():
    """A square handle loop 0.70 m away framing the wall 0.75 m away, as the part head marks it
    (loop and opening); a body to its left, 0.68 m away, not part."""
    depth = np.full((40, 40), 0.75, np.float32)
    part = np.zeros((40, 40), bool)
    part[10:30, 20:30] = True  # loop and opening
    depth[10:30, 20:30] = 0.70
    depth[14:26, 23:27] = 0.75  # the opening: wall behind the loop
    depth[5:35, 5:20] = 0.68
    return part, depth


def test_the_wall_seen_through_a_handle_is_no_part_of_it():
    part, depth = _handle_frame()
    out = without_seen_through(part, depth, 0.03)
    assert out[10:30, 20:30].sum() == part.sum() - 12 * 4  # the loop stays whole
    assert not out[14:26, 23:27].any()  # the opening goes
    assert without_seen_through(part, depth, 0.0 + 0.06).sum() == part.sum()  # a jump under 6 cm


def test_a_handle_behind_its_body_or_behind_a_crumb_stays():
    part, depth = _handle_frame()
    depth[14:26, 23:27] = 0.70  # no opening: the handle alone, behind the body (not part)
    assert (without_seen_through(part, depth, 0.03) == part).all()
    depth[12, 22] = depth[12, 23] = 0.60  # two pixels of a hook in front of the handle
    out = without_seen_through(part, depth, 0.03)
    assert out.sum() >= part.sum() - 2 and out[20, 21]


def test_the_largest_piece_can_be_kept_though_it_is_seen_through():
    """A mug seen from above: its inside, 8 cm behind its front wall, is most of its mask."""
    depth = np.full((40, 40), 2.0, np.float32)
    mug = np.zeros((40, 40), bool)
    mug[10:30, 10:30] = True
    depth[10:30, 10:30] = 0.78  # the inside
    depth[24:30, 10:30] = 0.70  # the front wall, a third of it
    assert not without_seen_through(mug, depth, 0.03)[10:24].any()
    assert (without_seen_through(mug, depth, 0.03, keep_largest=True) == mug).all()


def test_where_the_limited_part_was_all_body_the_surest_protrusion_is_the_part():
    """The head's share limit kept its surest pixels, all on the body, and the cut removed
    them; the handle was over its threshold too, less surely. The protruding piece with the
    most of the head's probability is the handle, whole, and none of the body."""
    from services.perception.parts import best_protrusion
    depth, whole, handle = _mug_picture()
    body = whole & ~handle
    limited = np.zeros_like(body)
    limited[110:125, 150:160] = body[110:125, 150:160]  # the limit's pick: a patch of body
    cut, fit = cut_to_protrusion(limited, whole, depth, K, LOOK_Y)
    assert cut.sum() < 8 and fit.axis is not None  # the cut left nothing worth a part
    prob = np.where(body, 0.99, 0.0).astype(np.float32)
    ys, xs = np.nonzero(handle)
    prob[ys[::2], xs[::2]] = 0.3  # half the handle over the threshold, less sure
    candidates = prob > 0.05
    found = best_protrusion(candidates, prob, whole, depth, K, LOOK_Y, fit, most=whole.sum())
    assert (found & handle).sum() >= 0.6 * handle.sum() and not (found & body & ~handle).any()
    # ... kept to the share the part may take, its surest pixels
    small = best_protrusion(candidates, prob, whole, depth, K, LOOK_Y, fit, most=20)
    assert small.sum() == 20 and (prob[small] == 0.3).all()
    # nothing fitted, or no candidate: no part
    assert not best_protrusion(candidates, prob, whole, depth, K, LOOK_Y, None, whole.sum()).any()
    assert not best_protrusion(candidates & body, prob, whole, depth, K, LOOK_Y, fit, 20).sum() >= 8


from services.perception.parts import colour_unlike, unlike_neighbours  # noqa: E402


def _mug_on_grey_rod(mug_rgb, rod_rgb=(77, 77, 82)):
    """A 60x60 picture: a mug's body (rows 32-49, cols 10-49) and handle (rows 20-31, cols
    25-34), a grey rod through the handle (rows 28-31, all columns) whose pixels there the
    network gave to the mug; the label is the handle with those rod pixels."""
    rgb = np.full((60, 60, 3), 150, np.uint8)
    mug = np.zeros((60, 60), bool)
    mug[32:50, 10:50] = True
    mug[20:32, 25:35] = True
    rgb[mug] = mug_rgb
    rgb[28:32, :] = rod_rgb
    rod = np.zeros_like(mug)
    rod[28:32, :] = True
    supporter = rod & ~mug  # the rod outside the mug: what the network called hook
    label = np.zeros_like(mug)
    label[20:32, 25:35] = True
    shading = np.random.default_rng(0).integers(-12, 13, rgb.shape)
    return np.clip(rgb + shading, 0, 255).astype(np.uint8), label, mug, supporter


def test_label_pixels_that_look_like_the_supporter_are_taken_back():
    rgb, label, mug, supporter = _mug_on_grey_rod((200, 40, 40))
    out = colour_unlike(rgb, label, mug, supporter)
    assert out is not None
    assert out[20:28, 25:35].all()  # the handle stays
    assert not out[28:32].any()  # the rod under it goes
    assert not (out & ~label).any()


def test_a_supportee_that_looks_like_its_supporter_gives_no_label():
    rgb, label, mug, supporter = _mug_on_grey_rod((80, 80, 84))
    assert colour_unlike(rgb, label, mug, supporter) is None


def test_too_little_to_sample_leaves_the_label_as_it_was():
    rgb, label, mug, supporter = _mug_on_grey_rod((200, 40, 40))
    tiny = np.zeros_like(supporter)
    tiny[0, :5] = True
    assert (colour_unlike(rgb, label, mug, tiny) == label).all()


def test_a_part_loses_what_looks_like_the_object_it_touches_and_not_what_is_far():
    rgb, label, mug, hook = _mug_on_grey_rod((40, 90, 210))
    out = unlike_neighbours(rgb, label, mug, [hook])
    assert out[20:28, 25:35].all() and not out[28:32].any()
    far = np.zeros_like(hook)
    far[0:10, 50:60] = True  # grey too, but nowhere near the part
    rgb[far] = (77, 77, 82)
    assert (unlike_neighbours(rgb, label, mug, [far]) == label).all()
    assert not unlike_neighbours(rgb, np.zeros_like(label), mug, [hook]).any()


def test_a_part_on_an_object_coloured_like_its_neighbour_is_left_as_it_was():
    rgb, label, mug, hook = _mug_on_grey_rod((80, 80, 84))
    assert (unlike_neighbours(rgb, label, mug, [hook]) == label).all()
