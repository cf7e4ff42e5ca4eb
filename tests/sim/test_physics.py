"""Physics decides hanging: real PhysX, procedural and real meshes, no rendering needed."""

from pathlib import Path

import numpy as np
import pytest
from hanging.schema import Action, Pose
from scipy.spatial.transform import Rotation

from services.sim import poses
from services.sim.core import SimWorld
from services.sim.scene import GeometrySpec, ObjectSpec, Scene, load_scene, random_scene

SCENES = Path(__file__).resolve().parents[2] / "services" / "sim" / "scenes"


@pytest.mark.parametrize(
    "kind,handle",
    [("peg", "round"), ("l_hook", "square"), ("s_hook", "d"), ("coat_rack_arm", "round")],
)
def test_mug_hung_by_handle_stays_on_hook(scenes, kind, handle):
    world = SimWorld(scenes.hanging_mug(kind, handle), render=False)
    assert world.is_hooked("mug_1", "hook_1")
    start = np.array(world.object_pose("mug_1").position)
    world.settle(3.0)
    end = np.array(world.object_pose("mug_1").position)
    assert world.is_hooked("mug_1", "hook_1"), f"mug left the {kind}: {start} -> {end}"
    assert not world.is_on_floor("mug_1")
    assert frozenset(("mug_1", "hook_1")) in world.true_contacts()
    assert end[2] > 1.0 and np.linalg.norm(end - start) < 0.15


def test_mug_body_on_hook_tip_falls_to_floor(scenes):
    world = SimWorld(scenes.body_on_tip(), render=False)
    assert not world.is_hooked("mug_1", "hook_1")
    world.settle(0.01)
    assert frozenset(("mug_1", "hook_1")) in world.true_contacts()  # it starts on the tip
    world.settle(3.0)
    assert world.is_on_floor("mug_1")
    assert not world.is_hooked("mug_1", "hook_1")
    assert world.object_pose("mug_1").position[2] < 0.1


def test_mug_on_table_stays_on_table():
    table = ObjectSpec(
        "table_1", "Table", GeometrySpec("table", {"height": 0.72}), Pose((0.5, 0.0, 0.0))
    )
    mug = ObjectSpec(
        "mug_1",
        "Mug",
        GeometrySpec("mug", {"handle_shape": "d"}),
        poses.make_pose((0.5, 0.1, 0.7205), Rotation.from_euler("z", 40, degrees=True)),
        body="dynamic",
        mass=0.3,
    )
    world = SimWorld(Scene("table_test", (table, mug)), render=False)
    world.settle(3.0)
    p = world.object_pose("mug_1")
    assert (
        abs(p.position[2] - 0.72) < 0.005
        and np.hypot(p.position[0] - 0.5, p.position[1] - 0.1) < 0.005
    )
    assert world.true_contacts() == {frozenset(("mug_1", "table_1"))}
    assert not world.is_on_floor("mug_1")


def test_real_beer_mug_hangs_on_ndf_rack_peg():
    world = SimWorld(load_scene(SCENES / "beermug_rack.json"), render=False)
    assert world.is_hooked("beermug_1", "rack_1")
    world.settle(3.0)
    assert world.is_hooked("beermug_1", "rack_1")
    assert frozenset(("beermug_1", "rack_1")) in world.true_contacts()
    assert world.object_pose("beermug_1").position[2] > 0.65  # above the table top (0.6)
    # the beer mug standing on the table stays there
    assert world.true_contacts() >= {frozenset(("beermug_2", "table_1"))}


def test_real_beer_mug_dropped_beside_the_peg_is_not_hooked():
    scene = load_scene(SCENES / "beermug_rack.json")
    mug = scene.object("beermug_1")
    moved = Pose(
        (mug.pose.position[0], mug.pose.position[1] + 0.12, mug.pose.position[2]),
        mug.pose.orientation,
    )
    objects = tuple(
        ObjectSpec(o.id, o.cls, o.geometry, moved, o.body, o.mass, o.friction)
        if o.id == "beermug_1"
        else o
        for o in scene.objects
    )
    world = SimWorld(Scene(scene.name, objects, robot=scene.robot), render=False)
    world.settle(3.0)
    assert not world.is_hooked("beermug_1", "rack_1")
    assert world.object_pose("beermug_1").position[2] < 0.69  # fell onto the table top or floor


def test_hook_wall_scene_hangs_what_it_says():
    world = SimWorld(load_scene(SCENES / "hook_wall.json"), render=False)
    world.settle(2.0)
    assert world.is_hooked("mug_1", "hook_1") and world.is_hooked("mug_2", "hook_2")
    assert world.is_hooked("mug_6", "hook_3")  # three mugs to watch: part_learning min_situations
    assert frozenset(("mug_3", "table_1")) in world.true_contacts()
    assert frozenset(("mug_4", "table_1")) in world.true_contacts()
    assert world.is_on_floor("mug_5")


def test_hanging_mugs_stop_swinging_within_ten_seconds():
    """A handle turning on a hook rod meets almost no friction in PhysX: without angular
    damping the scene's hanging mugs swung for 25 s (core.ANGULAR_DAMPING)."""
    world = SimWorld(load_scene(SCENES / "hook_wall.json"), render=False)
    world.settle(10.0)
    hanging = ("mug_1", "mug_2", "mug_6")
    spin = [float(np.linalg.norm(world._objects[m].body.angular_velocity)) for m in hanging]
    assert max(spin) < 0.05, spin
    assert world.is_hooked("mug_1", "hook_1") and world.is_hooked("mug_6", "hook_3")


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_random_scene_hanging_mugs_stay_hooked(seed):
    scene = random_scene(seed)
    world = SimWorld(scene, render=False)
    hung = [
        (m, h)
        for m in world.object_ids
        if m.startswith("mug")
        for h in world.object_ids
        if h.startswith("hook") and world.is_hooked(m, h)
    ]
    assert len(hung) == 2
    world.settle(2.0)
    for mug, hook in hung:
        assert world.is_hooked(mug, hook), f"seed {seed}: {mug} fell off {hook}"
        assert not world.is_on_floor(mug)


def test_random_rack_scene_hangs_on_the_rack():
    world = SimWorld(random_scene(5, support="rack", hooks=4, hanging=2), render=False)
    hung = [m for m in world.object_ids if m.startswith("mug") and world.is_hooked(m, "rack_1")]
    assert len(hung) == 2
    world.settle(2.0)
    assert all(world.is_hooked(m, "rack_1") for m in hung)


def test_lockstep_physics_is_deterministic(scenes):
    runs = []
    for _ in range(2):
        world = SimWorld(random_scene(3), render=False)
        world.settle(1.0)
        runs.append([world.object_pose(i) for i in world.object_ids])
    assert runs[0] == runs[1]


def test_true_gap_is_zero_in_contact_and_the_distance_between_shapes_otherwise():
    """Evaluation's near-miss measure (the perception bench's false contacts): a hanging mug
    touches its hook (gap 0) and hangs clear of the wall; a mug moved 5 cm up off the table
    is 5 cm above it."""
    world = SimWorld(random_scene(950002), render=False)
    world.settle(1.0)
    assert frozenset(("mug_2", "hook_3")) in world.true_contacts()
    assert world.true_gap("mug_2", "hook_3") < 0.001
    wall = world.true_gap("mug_2", "wall_1")
    assert 0.001 < wall < 0.02 and world.true_gap("wall_1", "mug_2") == pytest.approx(wall)
    # the wall's face is at x = 1.1: the gap is how far the mug's farthest point is from it
    assert wall == pytest.approx(1.1 - world._world_points("mug_2")[:, 0].max(), abs=0.002)
    on_table = world.true_gap("mug_3", "table_1")
    assert on_table < 0.001
    x, y, z = world.object_pose("mug_3").position
    up = Pose((x, y, z + 0.05), world.object_pose("mug_3").orientation)
    assert world.apply(Action("up", "place", "mug_3", pose=up)).ok  # no physics step after it
    assert world.true_gap("mug_3", "table_1") == pytest.approx(on_table + 0.05, abs=0.003)
    assert world.true_gap("mug_3", "floor") > 0.5


def test_bodies_physics_never_moves_touch_by_their_shapes():
    """The engine computes no contact between two static bodies, so a table standing on the
    floor is not in its contact set; the evaluation's ``truly_touching`` measures the gap."""
    from services.sim.core import FLOOR_ID

    def table(obj_id, x, z):
        return ObjectSpec(obj_id, "Table", GeometrySpec("table", {"height": 0.72}), Pose((x, 0.0, z)))

    mug = ObjectSpec("mug_1", "Mug", GeometrySpec("mug", {}), Pose((0.5, 0.0, 0.7205)),
                     body="dynamic", mass=0.3)
    world = SimWorld(Scene("static_pairs", (table("table_1", 0.5, 0.0), table("table_2", 2.0, 0.01), mug)),
                     render=False)
    world.settle(0.5)
    assert frozenset(("table_1", FLOOR_ID)) not in world.true_contacts()
    assert world.truly_touching("table_1", FLOOR_ID)
    assert not world.truly_touching("table_2", FLOOR_ID)  # 10 mm above it
    assert world.truly_touching("mug_1", "table_1")
    assert not world.truly_touching("mug_1", FLOOR_ID)  # a dynamic body: its contacts decide
