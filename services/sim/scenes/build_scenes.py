"""Regenerate the shipped scene files: ``python -m services.sim.scenes.build_scenes``.

The hanging mugs' poses are computed (``hang_pose``: hook axis through the handle hole), not
typed in; the NDF rack's peg axis is found from its mesh (principal axis of the peg group).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from hanging.schema import Pose
from scipy.spatial.transform import Rotation

from services.sim import assets, poses
from services.sim.scene import (
    CameraSpec,
    GeometrySpec,
    ObjectSpec,
    RobotSpec,
    Scene,
    hang_pose,
    save_scene,
)

HERE = Path(__file__).resolve().parent
ASSETS = HERE.parents[2] / "assets"
YAW_180 = (0.0, 0.0, 0.0, 1.0)  # hooks point -x, out of the wall towards the robot


def _upright(x: float, y: float, z: float, yaw_deg: float) -> Pose:
    return poses.make_pose((x, y, z), Rotation.from_euler("z", yaw_deg, degrees=True))


def hook_wall() -> Scene:
    objs = [
        ObjectSpec(
            "wall_1",
            "Wall",
            GeometrySpec("box", {"size": [0.1, 3.0, 2.5]}),
            Pose((1.15, 0, 1.25)),
            color=(0.86, 0.85, 0.8, 1),
        )
    ]
    hooks = [
        ("hook_1", {"kind": "peg", "length": 0.14, "radius": 0.007, "tilt_deg": 10}, (-0.45, 1.25)),
        (
            "hook_2",
            {"kind": "l_hook", "length": 0.14, "radius": 0.006, "tip_height": 0.03},
            (-0.15, 1.3),
        ),
        ("hook_3", {"kind": "s_hook", "length": 0.14, "radius": 0.005}, (0.15, 1.35)),
        ("hook_4", {"kind": "coat_rack_arm", "length": 0.15, "radius": 0.008}, (0.45, 1.2)),
    ]
    sites = {}
    for hook_id, params, (y, z) in hooks:
        spec = ObjectSpec(
            hook_id,
            "Hook",
            GeometrySpec("hook", params),
            Pose((1.1, y, z), YAW_180),
            color=(0.3, 0.3, 0.33, 1),
            friction=0.6,
        )
        objs.append(spec)
        segs = spec.geometry.build().hook_segments
        seg = segs[len(segs) // 2] if params["kind"] == "s_hook" else segs[0]
        sites[hook_id] = (poses.transform_points(spec.pose, seg), params["radius"])
    objs.append(
        ObjectSpec(
            "table_1",
            "Table",
            GeometrySpec("table", {"size": [0.6, 0.5], "height": 0.72}),
            Pose((0.75, -0.55, 0)),
            color=(0.6, 0.45, 0.3, 1),
        )
    )
    mugs = [
        (
            "mug_1",
            dict(
                radius=0.04,
                height=0.1,
                wall=0.005,
                handle_shape="round",
                handle_height=0.06,
                handle_reach=0.035,
                handle_thickness=0.008,
            ),
            (0.85, 0.2, 0.2),
            "hook_1",
        ),
        (
            "mug_2",
            dict(
                radius=0.037,
                height=0.095,
                wall=0.005,
                handle_shape="square",
                handle_height=0.055,
                handle_reach=0.032,
                handle_thickness=0.008,
            ),
            (0.2, 0.45, 0.85),
            "hook_2",
        ),
        (
            "mug_3",
            dict(
                radius=0.045,
                height=0.11,
                wall=0.006,
                handle_shape="d",
                handle_height=0.065,
                handle_reach=0.038,
                handle_thickness=0.009,
            ),
            (0.95, 0.8, 0.2),
            _upright(0.65, -0.62, 0.721, 0),
        ),
        (
            "mug_4",
            dict(
                radius=0.035,
                height=0.09,
                wall=0.004,
                handle_shape="round",
                handle_height=0.05,
                handle_reach=0.03,
                handle_thickness=0.007,
            ),
            (0.25, 0.7, 0.35),
            _upright(0.85, -0.45, 0.721, 120),
        ),
        (
            "mug_5",
            dict(
                radius=0.042,
                height=0.105,
                wall=0.005,
                handle_shape="square",
                handle_height=0.06,
                handle_reach=0.036,
                handle_thickness=0.009,
            ),
            (0.9, 0.9, 0.88),
            _upright(0.9, 0.2, 0.001, 200),
        ),
    ]
    for mug_id, params, rgb, where in mugs:
        if isinstance(where, str):
            seg, radius = sites[where]
            where = hang_pose(assets.make_mug(**params), seg, 0.7, radius)
        objs.append(
            ObjectSpec(
                mug_id,
                "Mug",
                GeometrySpec("mug", params),
                where,
                body="dynamic",
                mass=0.3,
                friction=0.8,
                color=(*rgb, 1),
            )
        )
    camera = CameraSpec(pose=poses.look_at((0.0, 0.0, 1.5), (1.0, 0.0, 0.85)))
    return Scene(
        "hook_wall",
        tuple(objs),
        robot=RobotSpec(gripper_pose=Pose((0.45, 0.45, 1.05)), cameras=(camera,)),
    )


def ndf_peg_axis() -> tuple[np.ndarray, float]:
    """The rack's peg: the mesh group that sticks out in +x; its principal axis and radius."""
    groups = assets._obj_groups(ASSETS / "ndf_rack" / "simple_rack.obj")
    peg = next(g for g in groups if g[:, 0].min() > 0.02 and g[:, 0].max() > 0.13 and len(g) > 100)
    centre = peg.mean(axis=0)
    axis = np.linalg.svd(peg - centre)[2][0]
    axis *= np.sign(axis[0])
    t = (peg - centre) @ axis
    radius = float(np.linalg.norm((peg - centre) - np.outer(t, axis), axis=1).max())
    return np.round(np.stack([centre + t.min() * axis, centre + t.max() * axis]), 4), round(
        radius, 4
    )


def beermug_rack() -> Scene:
    segment, peg_radius = ndf_peg_axis()
    rack_pose = Pose((0.85, 0.0, 0.6), YAW_180)
    rack = ObjectSpec(
        "rack_1",
        "Rack",
        GeometrySpec(
            mesh=ASSETS / "ndf_rack" / "simple_rack.obj",
            collision="components",
            hook_segments=segment[None],
        ),
        rack_pose,
        color=(1.0, 1.0, 0.94, 1),
        friction=0.5,
    )
    table = ObjectSpec(
        "table_1",
        "Table",
        GeometrySpec("table", {"size": [0.7, 0.6], "height": 0.6}),
        Pose((0.85, 0, 0)),
        color=(0.6, 0.45, 0.3, 1),
    )
    # handle of the beer mug (see assets/beermug): it spans x 0.048..0.127, its hole x 0.058..0.092
    mug_geometry = GeometrySpec(
        mesh=ASSETS / "beermug" / "BeerMugVisual.obj",
        collision="coacd",
        handle_box=np.array([[0.047, -0.015, -0.056], [0.13, 0.015, 0.06]]),
        handle_opening=np.array(
            [[0.058, 0, -0.024], [0.092, 0, -0.024], [0.092, 0, 0.027], [0.058, 0, 0.027]]
        ),
    )
    hung = hang_pose(
        mug_geometry.build(), poses.transform_points(rack_pose, segment), 0.75, peg_radius
    )
    amber = (0.75, 0.55, 0.2, 1)
    mug_1 = ObjectSpec(
        "beermug_1", "Mug", mug_geometry, hung, body="dynamic", mass=0.2, friction=1.0, color=amber
    )
    mug_2 = ObjectSpec(
        "beermug_2",
        "Mug",
        mug_geometry,
        _upright(0.75, 0.2, 0.6632, 150),
        body="dynamic",
        mass=0.2,
        friction=1.0,
        color=amber,
    )
    camera = CameraSpec(pose=poses.look_at((0.2, 0.05, 1.05), (0.85, 0.0, 0.75)))
    robot = RobotSpec(reach=1.6, gripper_pose=Pose((0.4, 0.4, 1.0)), cameras=(camera,))
    return Scene("beermug_rack", (table, rack, mug_1, mug_2), robot=robot)


if __name__ == "__main__":  # CoACD may run on a cache miss: keep the guard
    save_scene(hook_wall(), HERE / "hook_wall.json")
    save_scene(beermug_rack(), HERE / "beermug_rack.json")
    print("wrote", HERE / "hook_wall.json", HERE / "beermug_rack.json")
