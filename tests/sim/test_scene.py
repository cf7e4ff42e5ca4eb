"""Scene files: shipped scenes load, bad files fail naming the file and the field."""

import json
from pathlib import Path

import pytest

from services.sim.scene import SceneError, check_geometry, load_scene, random_scene, save_scene

SCENES = Path(__file__).resolve().parents[2] / "services" / "sim" / "scenes"


def test_shipped_scenes_load():
    wall = load_scene(SCENES / "hook_wall.json")
    classes = {o.cls for o in wall.objects}
    assert {"Wall", "Hook", "Table", "Mug"} <= classes
    assert len([o for o in wall.objects if o.cls == "Hook"]) >= 3
    assert wall.robot.cameras[0].name == "head_cam" and (
        wall.robot.cameras[0].width,
        wall.robot.cameras[0].height,
    ) == (320, 240)
    rack = load_scene(SCENES / "beermug_rack.json")
    mug = rack.object("beermug_1")
    assert mug.geometry.mesh.name == "BeerMugVisual.obj" and mug.geometry.mesh.is_file()
    assert "/work/shared" not in str(mug.geometry.mesh)  # nothing depends on the shared folder
    check_geometry(rack)


def _write(tmp_path, data, name="bad_scene.json"):
    path = tmp_path / name
    path.write_text(json.dumps(data) if not isinstance(data, str) else data)
    return path


def _base():
    return json.loads((SCENES / "hook_wall.json").read_text())


@pytest.mark.parametrize(
    "mutate,expected",
    [
        (
            lambda d: d["objects"][3]["pose"].__setitem__("position", [1, 2]),
            "bad_scene.json: objects[3].pose.position: expected 3 numbers",
        ),
        (lambda d: d["objects"][0].__setitem__("id", "Wall-1"), "objects[0].id"),
        (
            lambda d: d["objects"][1].__setitem__("id", "wall_1"),
            "objects[1].id: duplicate id 'wall_1'",
        ),
        (
            lambda d: d["objects"][2].__setitem__("body", "floating"),
            "objects[2].body: 'floating' is not one of",
        ),
        (
            lambda d: d["objects"][7]["geometry"].__setitem__("generator", "teapot"),
            "objects[7].geometry.generator",
        ),
        (
            lambda d: d["objects"][7]["pose"].__setitem__("orientation", [0, 0, 0, 0]),
            "objects[7].pose.orientation: quaternion",
        ),
        (lambda d: d["objects"][7].__setitem__("mass", -1), "objects[7].mass"),
        (
            lambda d: d["objects"][7].__setitem__("colour", [1, 0, 0]),
            "objects[7].colour: unknown field",
        ),
        (lambda d: d["objects"][7].pop("class"), "objects[7].class: missing"),
        (
            lambda d: d["robot"]["cameras"][0].__setitem__("resolution", [320]),
            "robot.cameras[0].resolution: expected 2 numbers",
        ),
        (
            lambda d: d["robot"]["cameras"][0].__setitem__("fx", 200.0),
            "robot.cameras[0].fovy_deg: give either",
        ),
        (lambda d: d["floor"].__setitem__("friction", "high"), "floor.friction: expected a number"),
        (
            lambda d: d["objects"].append(
                {"id": "mesh_1", "class": "Thing", "geometry": {"mesh": "nope.obj"}}
            ),
            "objects[12].geometry.mesh: file not found",
        ),
    ],
)
def test_invalid_scene_names_file_and_field(tmp_path, mutate, expected):
    data = _base()
    mutate(data)
    with pytest.raises(SceneError) as err:
        load_scene(_write(tmp_path, data))
    assert expected in str(err.value)
    assert str(err.value).startswith("bad_scene.json: ")


def test_invalid_json_and_missing_file(tmp_path):
    with pytest.raises(SceneError, match=r"broken.json: line 1 column \d+: invalid JSON"):
        load_scene(_write(tmp_path, "{", "broken.json"))
    with pytest.raises(SceneError, match="absent.json: cannot read"):
        load_scene(tmp_path / "absent.json")


def test_bad_generator_params_fail_at_load(tmp_path):
    data = _base()
    data["objects"][7]["geometry"]["params"]["handle_shape"] = "triangle"
    path = _write(tmp_path, data)
    with pytest.raises(
        SceneError, match=r"bad_scene.json: objects\[7\].geometry: mug: handle_shape"
    ):
        load_scene(path)
    scene = load_scene(path, build_geometry=False)  # syntax only
    with pytest.raises(SceneError, match=r"objects\[7\].geometry: mug: handle_shape"):
        check_geometry(scene)
    data["objects"][7]["geometry"]["params"] = {"radius": 0.04, "lid": True}
    with pytest.raises(SceneError, match=r"objects\[7\].geometry: mug: .*'lid'"):
        load_scene(_write(tmp_path, data))


def test_random_scene_is_reproducible_and_varied():
    a, b, c = random_scene(7), random_scene(7), random_scene(8)

    def dump(s):
        return json.dumps([(o.id, o.geometry.params, o.pose.position, o.color) for o in s.objects])

    assert dump(a) == dump(b)
    assert dump(a) != dump(c)
    mugs = [o for o in a.objects if o.cls == "Mug"]
    assert len(mugs) == 5 and len({o.geometry.params["radius"] for o in mugs}) > 1
    hooks = {
        o.geometry.params["kind"]
        for s in map(random_scene, range(6))
        for o in s.objects
        if o.cls == "Hook"
    }
    assert len(hooks) >= 3


def test_save_and_load_round_trip(tmp_path):
    scene = random_scene(4)
    save_scene(scene, tmp_path / "r4.json")
    again = load_scene(tmp_path / "r4.json")
    assert [o.id for o in again.objects] == [o.id for o in scene.objects]
    for x, y in zip(scene.objects, again.objects):
        assert x.geometry.params == y.geometry.params and x.body == y.body
        assert max(abs(p - q) for p, q in zip(x.pose.position, y.pose.position)) < 1e-5
    rack = load_scene(SCENES / "beermug_rack.json")
    save_scene(rack, tmp_path / "rack.json")
    assert (
        load_scene(tmp_path / "rack.json").object("beermug_1").geometry.mesh
        == rack.object("beermug_1").geometry.mesh
    )
