"""Settings of the pose solver, with defaults that work on the project machine."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class PoseSolverConfig:
    # Geometry from perception.
    voxel_m: float = 0.003  # resolution of every cloud and of the collision grid
    workspace_margin_m: float = 0.30  # obstacles further than this from the supporter are dropped
    min_points: int = 20  # a cloud with fewer points counts as "not in view"
    part_class: str = "MugSuppByHook"  # ObjectMask.class_name of the functional part
    revolve_unseen: bool = True  # complete the object's hidden side by its symmetry axis
    trim_part_on_body: bool = True  # hang: drop perceived part points on the body's wall
    grow_part_to_protrusion: bool = True  # hang: ... and add the rest of the protrusion it is on
    held_part_contact_m: float = 0.01  # set_down: no part seen -> the points a hook holds up
    # set_down: of the object, only what lies within this of its fitted body of revolution
    # (radially, past its wall; along its axis, past its ends) is moved; a handle reaches
    # 3-5 cm out. Live, a mug's mask held the coat-rack arm it hung on and the arm's knob:
    # the mug could not stand on its base with them below it (0: keep every point)
    body_reach_m: float = 0.05
    # Constraints.
    contact_tolerance_m: float = 0.012  # part-supporter distance that counts as contact
    clearance_m: float = 0.0005  # fcl: extra gap between object and obstacle sample blobs
    gap_voxels: int = 1  # free voxels left between the resting point and the supporter's top
    # Search.
    yaw_step_deg: float = 15.0
    # tilts about the object's minor horizontal axis (a mug's handle-hole axis)
    tilts_deg: tuple[float, ...] = (0.0, -30.0, 30.0, -60.0, 60.0, -90.0, 90.0)
    side_tilts_deg: tuple[float, ...] = ()  # about the object's main horizontal axis
    rest_points: int = 24  # resting-point samples of the moved geometry per orientation
    supporter_points: int = 16  # top-surface samples of the supporter
    # Cap of a request's time, clouds included. 2 s was too little live on a slower CPU
    # (session 19, run full93: all 12 hang searches hit it, 8 found no pose, 7 of them before
    # looking at one orientation; replayed alone, three of them found 8 poses in 1.5-2.4 s)
    time_limit_s: float = 5.0
    max_candidates: int = 8
    # set_down
    lift_m: float = 0.02  # first lift off the hook before sliding out along it
    # every point of the moved object is kept this much inside the robot's reach (the sim's
    # robot description): the gripper holds it somewhere on its surface
    reach_margin_m: float = 0.01
    # ... and the grip point this much: it is estimated from what was seen (perceived masks
    # that missed a hanging mug's handle top put it 2-3 cm low in 2 of 6 offline trials)
    grip_margin_m: float = 0.025
    exit_margin_m: float = 0.03  # how far past the hook's free end the part must travel
    table_edge_margin_m: float = 0.02
    # Each solve's request (with the views it merged) and reply are written here, for replay
    # offline (wire format: ``hanging.codec.decode``); "" writes nothing.
    dump_dir: str = ""
