"""How a set-down mug stands, from its pose (evaluation only)."""

import math

from hanging.standing import standing


def _about_x(deg: float):
    a = math.radians(deg) / 2
    return (math.cos(a), math.sin(a), 0.0, 0.0)


def test_on_its_base_on_its_side_and_on_its_rim():
    assert standing((1.0, 0.0, 0.0, 0.0)) == {"tilt_deg": 0.0, "upright": True,
                                              "upside_down": False}
    # a turn about the vertical changes nothing
    assert standing((math.cos(0.6), 0.0, 0.0, math.sin(0.6)))["tilt_deg"] == 0.0
    side = standing(_about_x(90.0))
    assert side["tilt_deg"] == 90.0 and not side["upright"] and not side["upside_down"]
    assert standing(_about_x(15.0))["upright"] and not standing(_about_x(25.0))["upright"]
    assert standing(_about_x(175.0))["upside_down"]
