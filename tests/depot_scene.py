"""A small user scene ("depot") made with trimesh in the test: a car with a rear plate and a roof
box, a billboard whose big sign is legible from far away (so the counterfactual filter has
something to drop), a wall and a shed. Used by the pipeline tests, which must not depend on the
procedural content."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh
import yaml


def _box(extents, at):
    m = trimesh.creation.box(extents)
    m.apply_translation(at)
    return m


def make_depot(folder: Path, tiny: bool = True) -> Path:
    folder = Path(folder)
    (folder / "meshes").mkdir(parents=True, exist_ok=True)
    car = trimesh.Scene()
    car.add_geometry(_box((4.2, 1.8, 1.3), (0, 0, 0.75)), node_name="hull", geom_name="hull")
    car.add_geometry(_box((0.04, 0.6, 0.16), (-2.12, 0, 0.55)), node_name="plate", geom_name="plate")
    car.add_geometry(_box((1.2, 0.9, 0.35), (0.2, 0, 1.58)), node_name="roofbox", geom_name="roofbox")
    car.export(folder / "meshes" / "car.glb")
    board = trimesh.Scene()
    board.add_geometry(_box((0.3, 0.3, 3.0), (0, 0, 1.5)), node_name="post", geom_name="post")
    board.add_geometry(_box((0.1, 4.0, 2.0), (0.2, 0, 4.0)), node_name="face", geom_name="face")
    board.export(folder / "meshes" / "billboard.glb")
    _box((0.3, 10.0, 3.0), (0, 0, 1.5)).export(folder / "meshes" / "wall.stl")
    _box((5.0, 4.0, 3.5), (0, 0, 1.75)).export(folder / "meshes" / "shed.obj")
    scene = {
        "id": "depot", "environment": "user", "extent": 40,
        "lighting": {"shadows": False},
        "bodies": [
            {"id": "car", "mesh": "meshes/car.glb", "kind": "vehicle", "position": [0, 0, 0], "yaw": 0,
             "color": [0.75, 0.1, 0.1]},
            {"id": "billboard", "mesh": "meshes/billboard.glb", "kind": "sign", "position": [0, 9, 0], "yaw": 180},
            {"id": "wall", "mesh": "meshes/wall.stl", "kind": "wall", "position": [9, -9, 0]},
            {"id": "shed", "mesh": "meshes/shed.obj", "kind": "building", "position": [-10, -12, 0]},
        ],
        "targets": [
            {"id": "car", "category": "car", "body": "car", "colour": "red", "evidence": [
                {"name": "rear_plate", "category": "Text Recognition", "attribute": "plate_text",
                 "answer": "kx4 27b", "link": "plate", "normal": [-1, 0, 0], "min_pixels": 120, "max_angle_deg": 70},
                {"name": "roof_box", "category": "Attribute Recognition", "attribute": "colour",
                 "answer": "blue", "link": "roofbox", "normal": [0, 0, 1], "min_pixels": 400, "max_angle_deg": 55},
            ]},
            {"id": "billboard", "category": "road_sign", "body": "billboard", "evidence": [
                {"name": "sign_text", "category": "Text Recognition", "attribute": "sign_text",
                 "answer": "depot", "link": "face", "normal": [1, 0, 0], "min_pixels": 20, "max_angle_deg": 85,
                 "min_unoccluded": 0.3},
            ]},
        ],
    }
    (folder / "depot.yaml").write_text(yaml.safe_dump(scene, sort_keys=False))
    spec = {
        "name": "depot", "seed": 3,
        "environments": [{"name": "depot", "scenes": 1, "scene_file": "depot.yaml"}],
        "starts": {"per_target": 1, "yaw_offsets_deg": [0, 30], "distance_m": [12, 16], "altitude_m": [5, 8]},
        "camera": {"width": 96, "height": 96} if tiny else {},
        "hemisphere": {"azimuth_step_deg": 90, "elevations_deg": [25, 55]},
        "endpoints": {"max_per_target": 1, "min_legible_parts": 1},
        "splits": {"val": 0.0, "test": 0.5},
        "output": {"episodes_per_shard": 2},
    }
    if tiny:
        # at 96 px a part covers ~5x fewer pixels than at 224: scale the thresholds with it
        for t in scene["targets"]:
            for e in t["evidence"]:
                e["min_pixels"] = max(8, e["min_pixels"] // 5)
        (folder / "depot.yaml").write_text(yaml.safe_dump(scene, sort_keys=False))
    (folder / "spec.yaml").write_text(yaml.safe_dump(spec, sort_keys=False))
    return folder / "spec.yaml"


def tree_digest(run: Path) -> dict[str, str]:
    """sha256 of the manifest and every shard of a run."""
    import hashlib
    out = {}
    for p in sorted([run / "manifest.json", *sorted((run / "shards").glob("*.mcap"))]):
        out[p.name] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


if __name__ == "__main__":  # pragma: no cover - a quick look by hand
    import sys
    print(make_depot(Path(sys.argv[1])))
    np.set_printoptions(precision=3)
