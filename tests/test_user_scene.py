"""User scene files: GLB meshes made by trimesh, loaded, rendered, collided; precise errors."""
from __future__ import annotations


import numpy as np
import pytest
import trimesh
import yaml
from PIL import Image

from pipeline.geometry import Camera, Pose
from pipeline.spec import ScenePlan, Spec
from pipeline.world import build_scene
from pipeline.world.simulator import World
from pipeline.world.user_scene import SceneFileError, load_scene_file


def _textured_quad(w: float, h: float, image: Image.Image) -> trimesh.Trimesh:
    """A quad in the x-z plane facing -y, with UVs and the image as its material."""
    m = trimesh.Trimesh([[-w / 2, 0, -h / 2], [w / 2, 0, -h / 2], [w / 2, 0, h / 2], [-w / 2, 0, h / 2]],
                        [[0, 1, 2], [0, 2, 3]], process=False)
    m.visual = trimesh.visual.TextureVisuals(uv=np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float),
                                             material=trimesh.visual.material.SimpleMaterial(image=image))
    return m


def write_assets(d):
    """Two GLB files: a truck (hull + textured rear plate as two geometries) and a wall."""
    (d / "meshes").mkdir()
    hull = trimesh.creation.box((4.0, 2.0, 2.0), transform=trimesh.transformations.translation_matrix([0, 0, 1.0]))
    hull.visual.face_colors = [200, 30, 30, 255]
    img = Image.new("RGB", (64, 16), (240, 240, 240))
    plate = _textured_quad(0.6, 0.15, img)
    plate.apply_translation([0, -1.001, 0.8])
    sc = trimesh.Scene()
    sc.add_geometry(hull, node_name="hull", geom_name="hull")
    sc.add_geometry(plate, node_name="plate", geom_name="plate")
    sc.export(d / "meshes" / "truck.glb")
    wall = trimesh.creation.box((0.05, 6.0, 3.0), transform=trimesh.transformations.translation_matrix([0, 0, 1.5]))
    trimesh.Scene(wall).export(d / "meshes" / "wall.glb")
    Image.new("RGB", (8, 8), (90, 90, 90)).save(d / "concrete.png")


def base_doc():
    return {
        "id": "yard",
        "extent": 30,
        "lighting": {"shadows": False, "sun_direction": [0.3, -0.2, 0.9]},
        "bodies": [
            {"id": "truck", "mesh": "meshes/truck.glb", "kind": "vehicle", "position": [0, 0, 0], "yaw": 90},
            {"id": "wall", "mesh": "meshes/wall.glb", "kind": "wall", "position": [6, 0, 0], "color": [0.5, 0.5, 0.55]},
        ],
        "targets": [{
            "category": "truck", "body": "truck", "colour": "red",
            "evidence": [{"name": "rear_plate", "category": "Text Recognition", "attribute": "plate_text",
                          "answer": "KX4 27B", "link": "plate", "normal": [0, -1, 0]},
                         {"name": "beside_wall", "category": "Spatial Reasoning", "attribute": "neighbour",
                          "answer": "wall", "body": "wall", "link": "wall", "normal": [-1, 0, 0]}],
        }],
    }


def write(d, doc, name="scene.yaml"):
    p = d / name
    p.write_text(yaml.safe_dump(doc, sort_keys=False))
    return p


def test_glb_scene_loads_renders_and_collides(tmp_path):
    write_assets(tmp_path)
    path = write(tmp_path, base_doc())
    scene = load_scene_file(path, seed=3)
    assert scene.id == "yard" and scene.seed == 3 and scene.environment == "user"
    assert [b.id for b in scene.bodies] == ["ground", "truck", "wall"]
    truck = scene.body("truck")
    assert sorted(p.name for p in truck.parts) == ["hull", "plate"]
    plate_part = next(p for p in truck.parts if p.name == "plate")
    assert plate_part.texture is not None and plate_part.texture.shape == (16, 64, 3)
    hull_part = next(p for p in truck.parts if p.name == "hull")
    assert hull_part.color[0] > 0.7 and hull_part.color[1] < 0.2          # the GLB's own colour
    t = scene.targets[0]
    assert t.id == "target_00" and t.size == pytest.approx((4.0, 2.0, 2.0), abs=2e-3)
    assert t.centre == pytest.approx((0.0, 0.0, 1.0), abs=2e-3)
    plate = t.evidence[0]
    # yaw 90 deg turns the body-frame normal -y into world +x, and the plate's centroid with it
    assert plate.normal == pytest.approx((1.0, 0.0, 0.0), abs=1e-9)
    assert plate.centre == pytest.approx((1.001, 0.0, 0.8), abs=1e-6)
    plan = ScenePlan("yard-x", "user", 3, 1, str(path))
    assert build_scene(plan, Spec()).mesh_hash() == scene.mesh_hash()

    cam = Camera(96, 96)
    with World(scene) as w:
        pose = Pose.looking_at((3.5, -0.5, 1.2), plate.centre)
        f = w.render(pose, cam)
        assert (f.seg_body == 1).sum() > 0 and w.part_mask(f, "truck", "plate").sum() > 0
        ev = w.evidence(pose, cam, t.id, frame=f)
        assert ev.pixels > 0 and ev.in_frustum and ev.parts["rear_plate"].pixels > 0
        assert ev.parts["rear_plate"].angle_deg < 25
        # the wall is between x = 5.975 and 6.025: collides, and the truck's hull is solid
        assert w.segment_collides((5, 0, 1.5), (7, 0, 1.5))
        assert not w.segment_collides((5, 4, 1.5), (7, 4, 1.5))
        assert w.segment_collides((-3, 0, 1.0), (3, 0, 1.0))
        assert w.clearance((5.0, 0.0, 1.5)) == pytest.approx(0.975, abs=0.01)


def test_parts_list_and_texture_and_y_up(tmp_path):
    write_assets(tmp_path)
    box = trimesh.creation.box((1, 2, 3))
    box.export(tmp_path / "meshes" / "box.stl")
    doc = base_doc()
    doc["bodies"].append({"id": "shed", "position": [0, 10, 0], "up": "y",
                          "parts": [{"name": "walls", "mesh": "meshes/box.stl", "color": [0.2, 0.8, 0.2]}]})
    doc["targets"][0]["evidence"][1].update({"body": "shed", "link": "walls", "centre": [0, 0, 1.5]})
    scene = load_scene_file(write(tmp_path, doc))
    shed = scene.body("shed")
    lo, hi = shed.parts[0].mesh.bounds
    assert hi - lo == pytest.approx((1, 3, 2))                  # y-up: its 2 m y extent became height
    assert scene.targets[0].evidence[1].centre == pytest.approx((0, 10, 1.5))
    doc["bodies"][2]["parts"][0]["texture"] = "concrete.png"
    with pytest.raises(SceneFileError, match=r"bodies\[2\]\.parts\[0\]\.texture: part 'walls' has no texture coordinates"):
        load_scene_file(write(tmp_path, doc))


@pytest.mark.parametrize("mutate, message", [
    (lambda d: d["bodies"][1].update(mesh="x.glb"), r"scene\.yaml: bodies\[1\]\.mesh: no such file 'x\.glb'"),
    (lambda d: d["bodies"][0].update(colour=[1, 0, 0]), r"scene\.yaml: bodies\[0\]\.colour: unknown field"),
    (lambda d: d.update(weather="rain"), r"scene\.yaml: weather: unknown field"),
    (lambda d: d["bodies"][0].update(scale="big"), r"scene\.yaml: bodies\[0\]\.scale: expected a number, got str 'big'"),
    (lambda d: d["bodies"][0].update(position=[1, 2]), r"scene\.yaml: bodies\[0\]\.position: expected a list of 3 numbers"),
    (lambda d: d["bodies"][1].update(color=[2, 0, 0]), r"scene\.yaml: bodies\[1\]\.color\[0\]: expected a finite number in \[0\.0, 1\.0\]"),
    (lambda d: d["lighting"].update(shadows="yes"), r"scene\.yaml: lighting\.shadows: expected true or false"),
    (lambda d: d["targets"][0]["evidence"][0].update(category="Colour"),
     r"scene\.yaml: targets\[0\]\.evidence\[0\]\.category: unknown category 'Colour'"),
    (lambda d: d["targets"][0]["evidence"][0].update(link="bumper"),
     r"scene\.yaml: targets\[0\]\.evidence\[0\]\.link: body 'truck' has no part 'bumper' \(its parts: hull, plate\)"),
    (lambda d: d["targets"][0].update(body="lorry"), r"scene\.yaml: targets\[0\]\.body: no body 'lorry'"),
    (lambda d: d["targets"][0]["evidence"][1].pop("normal"),
     r"scene\.yaml: targets\[0\]\.evidence\[1\]\.normal: missing required field"),
    (lambda d: d["bodies"][1].update(id="truck"), r"scene\.yaml: bodies\[1\]\.id: duplicate body id 'truck'"),
])
def test_bad_scene_files_name_file_and_field(tmp_path, mutate, message):
    write_assets(tmp_path)
    doc = base_doc()
    mutate(doc)
    with pytest.raises(SceneFileError, match=message):
        load_scene_file(write(tmp_path, doc))


def test_unreadable_files(tmp_path):
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "junk.glb").write_bytes(b"not a glb at all")
    doc = base_doc()
    doc["bodies"] = [{"id": "junk", "mesh": "meshes/junk.glb"}]
    doc["targets"] = []
    with pytest.raises(SceneFileError, match=r"scene\.yaml: bodies\[0\]\.mesh: trimesh cannot load"):
        load_scene_file(write(tmp_path, doc))
    (tmp_path / "bad.yaml").write_text("bodies: [ {id: a\n")
    with pytest.raises(SceneFileError, match=r"bad\.yaml: not valid YAML"):
        load_scene_file(tmp_path / "bad.yaml")
    with pytest.raises(SceneFileError, match=r"missing\.yaml: no such file"):
        load_scene_file(tmp_path / "missing.yaml")
    assert issubclass(SceneFileError, ValueError)


def test_cli_scene_list_and_preview(tmp_path, capsys):
    from pipeline.cli import main
    write_assets(tmp_path)
    path = write(tmp_path, base_doc())
    assert main(["scene", "list", str(path)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].split()[:3] == ["scene", "environment", "bodies"]
    row = out[2].split()
    assert row[:4] == ["yard", "user", "3", "target_00:truck"]
    assert row[4] == load_scene_file(path).mesh_hash()[:12]
    png = tmp_path / "out" / "preview.png"
    assert main(["scene", "preview", str(path), "--scene", "yard", "--out", str(png), "--size", "64"]) == 0
    with Image.open(png) as im:
        assert im.format == "PNG" and im.width > 600
    assert [p.name for p in png.parent.iterdir()] == ["preview.png"]        # no temporary left behind
    assert main(["scene", "preview", str(path), "--scene", "nope", "--out", str(png)]) == 2
    assert "no scene 'nope'" in capsys.readouterr().err
    doc = base_doc()
    doc["bodies"][1]["mesh"] = "x.glb"
    bad = write(tmp_path, doc, "broken.yaml")
    assert main(["scene", "list", str(bad)]) == 2
    assert "broken.yaml: bodies[1].mesh: no such file 'x.glb'" in capsys.readouterr().err
