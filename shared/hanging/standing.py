"""How a set-down object stands, from its ground-truth pose (evaluation only).

For meshes modelled standing on their base with z up (the shipped mugs, and the scene files'
upright placements), the body's symmetry axis is the mesh's z axis: its angle from world up
says whether the object stands on its base, on its rim, or lies on its side."""

from __future__ import annotations

import math

UPRIGHT_DEG = 20.0  # a mug whose axis is within this of vertical stands (on its base or rim)


def standing(orientation: tuple[float, float, float, float]) -> dict:
    """``tilt_deg`` (the mesh's z axis from world up), ``upright`` (on its base, within
    UPRIGHT_DEG) and ``upside_down`` (on its rim) for a quaternion (w, x, y, z)."""
    _w, x, y, _z = orientation
    tilt = math.degrees(math.acos(max(-1.0, min(1.0, 1 - 2 * (x * x + y * y)))))
    return {"tilt_deg": round(tilt, 1), "upright": tilt <= UPRIGHT_DEG,
            "upside_down": tilt >= 180.0 - UPRIGHT_DEG}
