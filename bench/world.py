"""World benchmark: scene build time, frame time against bare pybullet, swept-segment queries.

- Scene build time per environment (``pipeline.world.environments.generate``).
- ms per 224x224 frame of ``World.render`` beside a bare pybullet loop that renders the same
  bodies (the same visual shapes, the same view/projection and getCameraImage call, nothing
  else): the toolkit's overhead over pybullet, whose target is at most 10%.
- Swept-segment (``segment_collides``) query time for scenes of 100, 1,000 and 10,000 random
  boxes at constant density: target at most 100 us a query at 1,000 and growth well below linear.
"""
from __future__ import annotations

import math
import os
import platform
import statistics
import sys
import time

import numpy as np
import pybullet
import trimesh
from tqdm import tqdm

from pipeline.geometry import Camera, Pose
from pipeline.world.collision import CollisionWorld
from pipeline.world.preview import default_poses
from pipeline.world.scene import ENVIRONMENTS, Body, EvidencePart, Lighting, Part, Scene, Target
from pipeline.world.simulator import BulletScene, World, camera_matrices

COMMAND = "python -m bench world"
SEED = 0
N_TARGETS = 1          # as the default spec places them
FRAME_REPS = 4
QUERIES = 20000


def stand_in_scene(n_boxes: int = 60, seed: int = 0) -> Scene:
    """60 random coloured boxes, a ground and one box target with a plate (DESIGN.md's figure)."""
    rng = np.random.default_rng(seed)
    ground = Body("ground", "ground", [Part("ground", trimesh.creation.box(
        (120, 120, 0.02), transform=trimesh.transformations.translation_matrix([0, 0, -0.01])), (0.4, 0.5, 0.35, 1))])
    bodies = [ground]
    for i in range(n_boxes):
        e = rng.uniform(1.0, 6.0, 3)
        c = rng.uniform(-40, 40, 2)
        if np.hypot(*c) < 8:
            c = c / np.hypot(*c) * 8
        bodies.append(Body(f"box_{i:03d}", "building", [Part("b", trimesh.creation.box(
            e, transform=trimesh.transformations.translation_matrix([0, 0, e[2] / 2])), (*rng.uniform(0.2, 0.9, 3), 1.0))],
            position=(float(c[0]), float(c[1]), 0.0), yaw=float(rng.uniform(0, math.pi))))
    hull = trimesh.creation.box((1.8, 4.0, 1.4), transform=trimesh.transformations.translation_matrix([0, 0, 0.7]))
    plate = trimesh.creation.box((0.52, 0.02, 0.11), transform=trimesh.transformations.translation_matrix([0, -2.01, 0.5]))
    bodies.append(Body("car", "target", [Part("hull", hull, (0.7, 0.1, 0.1, 1)), Part("plate", plate, (0.95, 0.95, 0.9, 1))]))
    ev = EvidencePart("rear_plate", "Text Recognition", "plate_text", "KX4 27B", "car", "plate",
                      (0.0, -2.02, 0.5), (0.0, -1.0, 0.0))
    return Scene("stand-in-60-boxes", "stand_in", seed, bodies,
                 [Target("target_00", "car", "car", (0.0, 0.0, 0.7), (1.8, 4.0, 1.4), [ev])],
                 lighting=Lighting(shadows=False))


def bench_poses(scene: Scene) -> list[Pose]:
    poses = default_poses(scene, 4)
    c = np.asarray(scene.targets[0].centre) if scene.targets else np.zeros(3)
    for k in range(4):     # higher and farther views that take in more of the scene
        a = math.pi / 4 + k * math.pi / 2
        poses.append(Pose.looking_at(c + [18 * math.cos(a), 18 * math.sin(a), 12.0], c))
    return poses


def frame_times(scene: Scene, camera: Camera) -> tuple[float, float, float]:
    """(World.render ms, bare pybullet ms, World.evidence ms on a passed frame), medians."""
    world = World(scene)
    bare = BulletScene(scene)          # the same bodies and visual shapes in a client of its own
    light = scene.lighting
    poses = bench_poses(scene)
    t_world, t_bare, t_ev = [], [], []
    clock = time.process_time      # CPU time: robust to other work sharing the cores
    try:
        cid = bare.client

        def bare_frame(pose):
            view, proj = camera_matrices(pose, camera)
            pybullet.getCameraImage(
                camera.width, camera.height, view, proj, renderer=pybullet.ER_TINY_RENDERER,
                lightDirection=list(light.sun_direction), lightColor=[1.0, 1.0, 1.0], lightDistance=100.0,
                shadow=int(bool(light.shadows)), lightAmbientCoeff=light.ambient,
                lightDiffuseCoeff=light.diffuse, lightSpecularCoeff=light.specular,
                flags=pybullet.ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX, physicsClientId=cid)

        for rep in range(FRAME_REPS + 1):      # the first round warms caches and is not counted
            for j, pose in enumerate(poses):
                # alternate which goes first so neither always finds the caches warm
                for which in ((0, 1) if (rep + j) % 2 else (1, 0)):
                    t0 = clock()
                    if which == 0:
                        world.render(pose, camera)
                    else:
                        bare_frame(pose)
                    if rep:
                        (t_world if which == 0 else t_bare).append(clock() - t0)
        if scene.targets:
            for rep in range(2):
                for pose in poses:
                    frame = world.render(pose, camera)
                    t0 = clock()
                    world.evidence(pose, camera, scene.targets[0].id, frame=frame)
                    if rep:
                        t_ev.append(clock() - t0)
    finally:
        world.close()
        bare.close()
    med = statistics.median
    return 1e3 * med(t_world), 1e3 * med(t_bare), (1e3 * med(t_ev) if t_ev else float("nan"))


def collision_times(n: int, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    side = 10.0 * math.sqrt(n)                   # one box per 100 m^2 whatever n is
    ext = rng.uniform(1.0, 6.0, (n, 3))
    ext[:, 2] = rng.uniform(2.0, 20.0, n)
    xy = rng.uniform(-side / 2, side / 2, (n, 2))
    meshes = [trimesh.creation.box(e, transform=trimesh.transformations.translation_matrix([p[0], p[1], e[2] / 2]))
              for e, p in zip(ext, xy)]
    t0 = time.perf_counter()
    cw = CollisionWorld(radius=0.4, extent=side / 2, meshes=meshes)
    build = time.perf_counter() - t0
    a = np.column_stack([rng.uniform(-side / 2, side / 2, (QUERIES, 2)), rng.uniform(0.5, 25.0, QUERIES)])
    d = rng.normal(size=(QUERIES, 3))
    b = a + d / np.linalg.norm(d, axis=1, keepdims=True) * 1.0     # 1 m: a 10 Hz step at 10 m/s
    hits = 0
    t0 = time.process_time()
    for p0, p1 in zip(a, b):
        hits += cw.segment_collides(p0, p1)
    per = (time.process_time() - t0) / QUERIES
    t0 = time.process_time()
    for p in a[:2000]:
        cw.clearance(p)
    clr = (time.process_time() - t0) / 2000
    return {"n": n, "build_s": build, "us": 1e6 * per, "hit": hits / QUERIES, "clear_us": 1e6 * clr}


def machine() -> str:
    return (f"{platform.machine()} {platform.processor() or ''}, {os.cpu_count()} logical CPUs, "
            f"Python {sys.version.split()[0]}, pybullet {pybullet.getAPIVersion()}").replace(" ,", ",")


def main() -> str:
    cam = Camera(224, 224)
    lines = ["## World: scenes, rendering, collision", "",
             f"Command: `{COMMAND}` (part of `make bench`). Machine: {machine()}.", ""]
    try:
        from pipeline.world.environments import generate
    except ImportError as e:
        generate = None
        lines += [f"Procedural environments are not in this checkout ({e}); rendering is measured on a "
                  "stand-in scene of 60 random boxes and a target.", ""]
    rows = []
    scenes: list[tuple[str, Scene]] = []
    if generate is not None:
        failed = []
        for env in tqdm(ENVIRONMENTS, desc="build", file=sys.stderr):
            ts = []
            try:
                for k in range(2):
                    t0 = time.perf_counter()
                    s = generate(env, seed=SEED + k, scene_id=f"{env}-bench{k}", n_targets=N_TARGETS)
                    ts.append(time.perf_counter() - t0)
            except Exception as e:          # report it and measure the others
                failed.append(f"{env}: {type(e).__name__}: {e}")
                continue
            scenes.append((env, s))
            rows.append((env, statistics.mean(ts), s))
        if failed:
            lines += ["Environments that failed to build: " + "; ".join(failed) + ".", ""]
        if not scenes:
            scenes.append(("stand-in (60 boxes)", stand_in_scene()))
    else:
        scenes.append(("stand-in (60 boxes)", stand_in_scene()))
    lines += ["### Frames, 224x224, TinyRenderer", "",
              "CPU time (process_time, so other work on the shared cores does not count), median over 8 poses x 4 rounds (4 around the first target at ~3x its radius, 4 high views). "
              "`World.render` returns RGB, metric depth and body/part segmentation mapped to the scene; the "
              "bare loop is the same view/projection plus the same `getCameraImage` call on a client holding "
              "the same visual shapes, the two alternating which runs first. `evidence` is `World.evidence` on the passed frame (one isolated render "
              "per body in question plus the bookkeeping).", ""]
    if rows:
        lines += [f"Build time: mean of seeds {SEED} and {SEED + 1}, {N_TARGETS} target(s) a scene.", "",
                  "| environment | build (s) | bodies | triangles | World.render (ms) | bare pybullet (ms) | overhead | evidence (ms) |",
                  "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    else:
        lines += ["| scene | bodies | triangles | World.render (ms) | bare pybullet (ms) | overhead | evidence (ms) |",
                  "| --- | ---: | ---: | ---: | ---: | ---: | ---: |"]
    overheads = []
    for i, (name, s) in enumerate(tqdm(scenes, desc="frames", file=sys.stderr)):
        tw, tb, te = frame_times(s, cam)
        over = (tw - tb) / tb
        overheads.append(over)
        tris = sum(len(p.mesh.faces) for b in s.bodies for p in b.parts)
        cells = [name] + ([f"{rows[i][1]:.2f}"] if rows else []) + [
            str(len(s.bodies)), str(tris), f"{tw:.2f}", f"{tb:.2f}", f"{100 * over:+.1f}%", f"{te:.2f}"]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", f"Overhead over bare pybullet: at most {100 * max(overheads):+.1f}% (target: at most +10%).", ""]

    lines += ["### Swept-segment queries (python-fcl, DynamicAABBTree)", "",
              f"Random boxes (1-6 m wide, 2-20 m tall) at one per 100 m^2 plus the ground; {QUERIES} random 1 m "
              "segments (a 10 Hz step at 10 m/s) of a 0.4 m sphere at 0.5-25 m height, each one discrete "
              "capsule query. Clearance: one distance query per point. CPU time per query.", "",
              "| objects | manager build (s) | segment query (us) | hit rate | clearance query (us) |",
              "| ---: | ---: | ---: | ---: | ---: |"]
    res = [collision_times(n) for n in tqdm((100, 1000, 10000), desc="collision", file=sys.stderr)]
    for r in res:
        lines.append(f"| {r['n']:,} | {r['build_s']:.2f} | {r['us']:.1f} | {100 * r['hit']:.1f}% | {r['clear_us']:.1f} |")
    growth = res[-1]["us"] / res[0]["us"]
    lines += ["", f"Query time grows x{growth:.2f} from 100 to 10,000 objects (x100 would be linear); "
              f"{res[1]['us']:.1f} us at 1,000 (target: at most 100 us).", ""]
    return "\n".join(lines)


if __name__ == "__main__":
    print(main())
