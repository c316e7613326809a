"""The simulator: a scene rendered by pybullet and collided by python-fcl.

``World(scene)`` opens its own pybullet client in DIRECT mode (several Worlds may live in one
process). Each scene Body becomes one multibody whose base is part 0 and whose other parts are
fixed links, so pybullet's object-and-link segmentation gives the body and part of every pixel.
Rendering uses TinyRenderer on the CPU by default (deterministic); ``renderer="egl"`` uses
pybullet's EGL plugin with the hardware OpenGL path and raises ``RendererUnavailable`` where the
plugin cannot load, never falling back silently.

``World.evidence`` answers what a view of a target shows (see ``pipeline.world.evidence``): the
full render gives the visible pixels; the same pose rendered in a second client that holds only
the bodies in question gives the pixels they would cover with nothing in front, and the ratio is
the unoccluded share.
"""
from __future__ import annotations

import dataclasses
import hashlib
import math
import os
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass

import cv2
import numpy as np
import pybullet
import trimesh
from PIL import Image

from ..geometry import Camera, Pose
from .collision import CollisionWorld
from .evidence import PartEvidence, TargetEvidence, foreshortening, part_evidence, survives
from .scene import Body, Part, Scene
from .sensor import Fog, Shot, Sun, develop

# createVisualShape's in-memory mesh limits (pybullet 3.2.7); larger meshes go through an OBJ file.
_MAX_VERTICES = 131072
_MAX_INDICES = 524288
# Per-corner normals within this angle of the vertex normal are smoothed; sharper edges stay flat.
_CREASE_COS = math.cos(math.radians(30.0))
SURFACE_SAMPLES = 1024
PART_SAMPLES = 256
# seg = uid + ((link + 1) << 24) in an int32: link + 1 must stay below 128
_PARTS_PER_MULTIBODY = 127
SURFACE_SEED = 0


class RendererUnavailable(Exception):
    """The requested renderer cannot run on this machine."""


@dataclass
class Frame:
    rgb: np.ndarray        # (H, W, 3) uint8
    depth: np.ndarray      # (H, W) float32, metres along the optical axis (far for sky)
    seg_body: np.ndarray   # (H, W) int32: index into scene.bodies, -1 for sky
    seg_link: np.ndarray   # (H, W) int32: index into that body's parts, -1 for none
    clean: np.ndarray | None = None   # the render before the air and the camera model, where they changed it


def camera_matrices(pose: Pose, camera: Camera) -> tuple[list, list]:
    """pybullet view and projection matrices matching ``Camera.project`` for ``pose``."""
    eye = pose.position
    fwd = pose.forward
    right = np.array([math.sin(pose.yaw), -math.cos(pose.yaw), 0.0])
    up = np.cross(right, fwd)
    view = pybullet.computeViewMatrix(eye.tolist(), (eye + fwd).tolist(), up.tolist())
    proj = pybullet.computeProjectionMatrixFOV(camera.fov_deg, camera.aspect, camera.near, camera.far)
    return view, proj


def render_arrays(mesh: trimesh.Trimesh, scale: float = 1.0):
    """Per-corner vertices, indices, normals and (optionally) UVs for createVisualShape.

    Vertices are split per face so flat faces shade flat; a corner keeps the smooth vertex
    normal only where it is close to its face's normal (curved surfaces stay smooth)."""
    faces = np.asarray(mesh.faces, dtype=np.int64)
    verts = np.asarray(mesh.vertices, dtype=np.float64)[faces].reshape(-1, 3) * scale
    fn = np.repeat(np.asarray(mesh.face_normals, dtype=np.float64), 3, axis=0)
    vn = np.asarray(mesh.vertex_normals, dtype=np.float64)[faces].reshape(-1, 3)
    use_smooth = np.sum(fn * vn, axis=1) >= _CREASE_COS
    normals = np.where(use_smooth[:, None], vn, fn)
    uv = getattr(mesh.visual, "uv", None)
    uvs = None
    if uv is not None and len(uv) == len(mesh.vertices):
        uvs = np.asarray(uv, dtype=np.float64)[faces].reshape(-1, 2)
    indices = np.arange(len(verts), dtype=np.int64)
    return verts, indices, normals, uvs


def _write_obj(path: str, verts, normals, uvs) -> None:
    with open(path, "w") as f:
        for v in verts:
            f.write(f"v {v[0]:.6f} {v[1]:.6f} {v[2]:.6f}\n")
        for n in normals:
            f.write(f"vn {n[0]:.6f} {n[1]:.6f} {n[2]:.6f}\n")
        if uvs is not None:
            for t in uvs:
                f.write(f"vt {t[0]:.6f} {t[1]:.6f}\n")
        for i in range(0, len(verts), 3):
            a, b, c = i + 1, i + 2, i + 3
            if uvs is not None:
                f.write(f"f {a}/{a}/{a} {b}/{b}/{b} {c}/{c}/{c}\n")
            else:
                f.write(f"f {a}//{a} {b}//{b} {c}//{c}\n")


def _yaw_quaternion(yaw: float) -> list[float]:
    return [0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0)]


_EGL_PROBE = """
import sys, pkgutil, pybullet as p
c = p.connect(p.DIRECT)
egl = pkgutil.get_loader('eglRenderer')
name = egl.get_filename() if egl else None
if not name:
    print('pybullet was built without the eglRenderer plugin'); sys.exit(3)
pid = p.loadPlugin(name, '_eglRendererPlugin', physicsClientId=c)
if pid < 0:
    print('loadPlugin(eglRenderer) failed: no usable EGL device or driver'); sys.exit(4)
p.getCameraImage(8, 8, renderer=p.ER_BULLET_HARDWARE_OPENGL, physicsClientId=c)
print('ok')
"""
_egl_status: tuple[bool, str] | None = None


def _probe_egl() -> tuple[bool, str]:
    """Load the EGL plugin in a child process first: a broken driver can kill the process."""
    global _egl_status
    if _egl_status is None:
        try:
            r = subprocess.run([sys.executable, "-c", _EGL_PROBE], capture_output=True, text=True, timeout=60)
            lines = r.stdout.strip().splitlines()
            out = next((ln for ln in reversed(lines) if ln.startswith(("ok", "pybullet was", "loadPlugin"))), "")
            if r.returncode == 0 and out == "ok":
                _egl_status = (True, "ok")
            else:
                why = out if r.returncode in (3, 4) else f"the EGL probe exited with status {r.returncode}"
                _egl_status = (False, why)
        except (OSError, subprocess.TimeoutExpired) as e:
            _egl_status = (False, f"the EGL probe did not finish ({e})")
    return _egl_status


class BulletScene:
    """One pybullet DIRECT client holding some of a scene's bodies, with its own temp dir.
    ``masks_only``: its renders are read for their segmentation masks alone (the evidence's
    reference renders), so they skip the sun's shadow pass, which changes colours only and
    costs about as much as the rest of a TinyRenderer frame."""

    def __init__(self, scene: Scene, body_indices=None, renderer: str = "tiny", masks_only: bool = False):
        self.scene = scene
        self.renderer = renderer
        self.masks_only = masks_only
        self.client = pybullet.connect(pybullet.DIRECT)
        if self.client < 0:
            raise RuntimeError("pybullet.connect(DIRECT) failed")
        self._tmp = tempfile.mkdtemp(prefix="fgeqa-world-")
        self._textures: dict[bytes, int] = {}
        self._n_obj = 0
        self._plugin = None
        try:
            if renderer == "egl":
                self._load_egl()
            pybullet.configureDebugVisualizer(pybullet.COV_ENABLE_GUI, 0, physicsClientId=self.client)
            indices = range(len(scene.bodies)) if body_indices is None else body_indices
            uid_to_body, uid_offset = {}, {}
            for bi in indices:
                for uid, first in self._add_body(scene.bodies[bi]):
                    uid_to_body[uid] = bi
                    uid_offset[uid] = first
            n = max(uid_to_body, default=-1) + 1
            self._uid_map = np.full(n + 1, -1, dtype=np.int32)    # last entry: the sky sentinel
            self._part_offset = np.zeros(n + 1, dtype=np.int32)
            for uid, first in uid_offset.items():
                self._part_offset[uid] = first
            self._split = any(uid_offset.values())
            sky = np.round(np.asarray(scene.lighting.sky_color, dtype=np.float64)[:3] * 255.0).astype(np.uint8)
            self._sky_rgba32 = np.append(sky, np.uint8(255)).view(np.uint32)[0]
            for uid, bi in uid_to_body.items():
                self._uid_map[uid] = bi
        except BaseException:
            self.close()
            raise
        if renderer != "egl":     # TinyRenderer has read every file; a killed process leaves none behind
            self._remove_tmp()

    def _load_egl(self) -> None:
        ok, why = _probe_egl()
        if not ok:
            raise RendererUnavailable(
                f"renderer 'egl' is unavailable here: {why}. Use renderer 'tiny' (pybullet's "
                "TinyRenderer on the CPU), the deterministic default.")
        import pkgutil
        egl = pkgutil.get_loader("eglRenderer")
        pid = pybullet.loadPlugin(egl.get_filename(), "_eglRendererPlugin", physicsClientId=self.client)
        if pid < 0:
            raise RendererUnavailable("renderer 'egl': loadPlugin(eglRenderer) failed in this process; "
                                      "use renderer 'tiny'.")
        self._plugin = pid

    def _texture_id(self, texture: np.ndarray) -> int:
        tex = np.ascontiguousarray(texture, dtype=np.uint8)
        if tex.ndim == 3 and tex.shape[2] == 4:
            tex = tex[..., :3]
        key = hashlib.sha1(repr(tex.shape).encode() + tex.tobytes()).digest()
        if key not in self._textures:
            path = os.path.join(self._tmp, f"tex{len(self._textures):05d}.png")
            Image.fromarray(tex).save(path)
            tid = pybullet.loadTexture(path, physicsClientId=self.client)
            if tid < 0:
                raise RuntimeError(f"pybullet could not load texture {path}")
            self._textures[key] = tid
        return self._textures[key]

    def _visual_shape(self, part: Part, scale: float) -> int:
        verts, indices, normals, uvs = render_arrays(part.mesh, scale)
        if part.texture is not None and uvs is None:
            raise ValueError(f"part {part.name!r} has a texture but its mesh has no UVs (mesh.visual.uv)")
        rgba = [1.0, 1.0, 1.0, 1.0] if part.texture is not None else [float(c) for c in part.color]
        if len(rgba) == 3:
            rgba.append(1.0)
        # The EGL plugin's shape converter crashes on in-memory meshes: it gets OBJ files.
        if self.renderer != "egl" and len(verts) <= _MAX_VERTICES and len(indices) <= _MAX_INDICES:
            kw = dict(vertices=verts.tolist(), indices=indices.tolist(), normals=normals.tolist())
            if uvs is not None:
                kw["uvs"] = uvs.tolist()
            vs = pybullet.createVisualShape(pybullet.GEOM_MESH, rgbaColor=rgba, physicsClientId=self.client, **kw)
        else:
            path = os.path.join(self._tmp, f"mesh{self._n_obj:05d}.obj")
            self._n_obj += 1
            _write_obj(path, verts, normals, uvs)
            vs = pybullet.createVisualShape(pybullet.GEOM_MESH, fileName=path, rgbaColor=rgba,
                                            physicsClientId=self.client)
        if vs < 0:
            raise RuntimeError(f"pybullet could not create the visual shape of part {part.name!r}")
        return vs

    def _add_body(self, body: Body) -> list[tuple[int, int]]:
        """Create the body's multibodies: [(pybullet uid, index of its first part)].

        Segmentation packs ``link + 1`` into the top bits of an int32, so one multibody holds at
        most ``_PARTS_PER_MULTIBODY`` parts; a body with more is split over several."""
        out = []
        for first in range(0, len(body.parts), _PARTS_PER_MULTIBODY):
            parts = body.parts[first:first + _PARTS_PER_MULTIBODY]
            shapes = [self._visual_shape(p, body.scale) for p in parts]
            n = len(shapes) - 1
            uid = pybullet.createMultiBody(
                baseMass=0, baseCollisionShapeIndex=-1, baseVisualShapeIndex=shapes[0],
                basePosition=[float(c) for c in body.position], baseOrientation=_yaw_quaternion(body.yaw),
                linkMasses=[0] * n, linkCollisionShapeIndices=[-1] * n, linkVisualShapeIndices=shapes[1:],
                linkPositions=[[0, 0, 0]] * n, linkOrientations=[[0, 0, 0, 1]] * n,
                linkInertialFramePositions=[[0, 0, 0]] * n, linkInertialFrameOrientations=[[0, 0, 0, 1]] * n,
                linkParentIndices=[0] * n, linkJointTypes=[pybullet.JOINT_FIXED] * n,
                linkJointAxis=[[0, 0, 1]] * n, physicsClientId=self.client)
            if uid < 0:
                raise RuntimeError(f"pybullet could not create body {body.id!r}")
            for link, part in enumerate(parts):
                if part.texture is not None:
                    pybullet.changeVisualShape(uid, link - 1, textureUniqueId=self._texture_id(part.texture),
                                               physicsClientId=self.client)
            out.append((uid, first))
        return out

    def camera_image(self, pose: Pose, camera: Camera):
        """The raw getCameraImage call (what the benchmark compares against bare pybullet)."""
        view, proj = camera_matrices(pose, camera)
        light = self.scene.lighting
        renderer = pybullet.ER_BULLET_HARDWARE_OPENGL if self.renderer == "egl" else pybullet.ER_TINY_RENDERER
        return pybullet.getCameraImage(
            camera.width, camera.height, view, proj, renderer=renderer,
            lightDirection=[float(c) for c in light.sun_direction], lightColor=[float(c) for c in light.sun_color],
            lightDistance=100.0, shadow=int(bool(light.shadows) and not self.masks_only),
            lightAmbientCoeff=float(light.ambient), lightDiffuseCoeff=float(light.diffuse),
            lightSpecularCoeff=float(light.specular),
            flags=pybullet.ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX, physicsClientId=self.client)

    def render(self, pose: Pose, camera: Camera) -> Frame:
        w, h, rgba, depth, seg = self.camera_image(pose, camera)
        rgba = np.ascontiguousarray(np.asarray(rgba, dtype=np.uint8).reshape(h, w, 4))
        zbuf = np.asarray(depth, dtype=np.float32).reshape(h, w)
        n, f = np.float32(camera.near), np.float32(camera.far)
        depth_m = (f * n) / (f - (f - n) * zbuf)
        seg = np.asarray(seg, dtype=np.int32).reshape(h, w)
        # sky is -1: its uid bits (all ones) clip onto the map's -1 sentinel, its link shifts to -1.
        # (Written for speed: the post-processing must stay a small share of the render time.)
        uid = np.minimum(seg & 0xFFFFFF, len(self._uid_map) - 1)
        seg_body = np.take(self._uid_map, uid)
        seg_link = seg >> 24
        if self._split:
            seg_link += np.take(self._part_offset, uid)
        sky = seg_body < 0
        if sky.any():
            if not rgba.flags.writeable:
                rgba = rgba.copy()
            np.copyto(rgba.view(np.uint32).reshape(h, w), self._sky_rgba32, where=sky)
            np.copyto(depth_m, f, where=sky)
            np.copyto(seg_link, -1, where=sky)
        rgb = cv2.cvtColor(rgba, cv2.COLOR_RGBA2RGB)
        return Frame(rgb=rgb, depth=depth_m, seg_body=seg_body, seg_link=seg_link)

    def close(self) -> None:
        if self.client is not None and self.client >= 0:
            try:
                if self._plugin is not None:
                    pybullet.unloadPlugin(self._plugin, physicsClientId=self.client)
                pybullet.disconnect(physicsClientId=self.client)
            except pybullet.error:
                pass
        self.client = None
        self._remove_tmp()

    def _remove_tmp(self) -> None:
        if self._tmp and os.path.isdir(self._tmp):
            shutil.rmtree(self._tmp, ignore_errors=True)
        self._tmp = None


class World:
    """A scene ready to render, to measure evidence in and to collide against."""

    def __init__(self, scene: Scene, renderer: str = "tiny", uav_radius: float = 0.4):
        if renderer not in ("tiny", "egl"):
            raise ValueError(f"renderer must be 'tiny' or 'egl', not {renderer!r}")
        self.scene = scene
        self.renderer = renderer
        self.uav_radius = float(uav_radius)
        self._body_index = {b.id: i for i, b in enumerate(scene.bodies)}
        self._part_index = [{p.name: j for j, p in enumerate(b.parts)} for b in scene.bodies]
        self._isolated: dict = {}          # body index -> its scene alone; ("parts", target) -> parts alone
        self._samples: dict[str, np.ndarray] = {}
        self._collision: CollisionWorld | None = None
        self._bullet = BulletScene(scene, None, renderer)

    # -- rendering -------------------------------------------------------------------------
    def render(self, pose: Pose, camera: Camera, shot: Shot | None = None) -> Frame:
        """The view from ``pose``: the scene's air (fog) and, given a ``shot``, the camera model
        applied (``pipeline.world.sensor.develop``); ``Frame.clean`` then keeps the bare render."""
        frame = self._bullet.render(pose, camera)
        lit = self.scene.lighting
        air = Fog(lit.fog_visibility_m, tuple(lit.sky_color)) if lit.fog_visibility_m > 0 else None
        if shot is not None or air is not None:
            frame.clean = frame.rgb
            frame.rgb = develop(frame.rgb, frame.depth, camera, pose, shot, air,
                                Sun(tuple(lit.sun_direction), tuple(lit.sun_color)))
        return frame

    def body_index(self, body_id: str) -> int:
        try:
            return self._body_index[body_id]
        except KeyError:
            raise KeyError(f"scene {self.scene.id}: no body {body_id!r}") from None

    def part_index(self, body_id: str, part_name: str) -> tuple[int, int]:
        bi = self.body_index(body_id)
        try:
            return bi, self._part_index[bi][part_name]
        except KeyError:
            raise KeyError(f"scene {self.scene.id}: body {body_id!r} has no part {part_name!r}") from None

    def part_mask(self, frame: Frame, body_id: str, part_name: str) -> np.ndarray:
        bi, pi = self.part_index(body_id, part_name)
        return (frame.seg_body == bi) & (frame.seg_link == pi)

    # -- evidence --------------------------------------------------------------------------
    def _isolated_render(self, bi: int, pose: Pose, camera: Camera) -> Frame:
        """Body ``bi`` rendered with nothing else in the scene."""
        bs = self._isolated.get(bi)
        if bs is None:
            bs = self._isolated[bi] = BulletScene(self.scene, (bi,), self.renderer, masks_only=True)
        return bs.render(pose, camera)

    def _parts_alone(self, target) -> tuple[BulletScene, list[tuple[str, str]]]:
        """A scene holding only the target's evidence parts, each as its own body: one render
        shows every part with nothing else in front (neither occluders nor the target's other
        parts); its body index k is the k-th (body id, link) returned."""
        key = ("parts", target.id)
        if key not in self._isolated:
            links = list(dict.fromkeys((e.body_id, e.link) for e in target.evidence))
            bodies = []
            for body_id, link in links:
                b = self.scene.body(body_id)
                bodies.append(dataclasses.replace(b, id=f"{body_id}:{link}", parts=[p for p in b.parts if p.name == link]))
            alone = dataclasses.replace(self.scene, bodies=bodies, targets=[])
            self._isolated[key] = (BulletScene(alone, None, self.renderer, masks_only=True), links)
        return self._isolated[key]

    def surface_samples(self, target_id: str) -> np.ndarray:
        """Area-weighted surface points of the target's body (world frame), fixed seed, cached."""
        t = self.scene.target(target_id)
        return self._samples_of(t.body_id, None)

    def _samples_of(self, body_id: str, links: tuple[str, ...] | None) -> np.ndarray:
        """Area-weighted surface points of a body, or of some of its parts (world frame)."""
        key = (body_id, links)
        if key not in self._samples:
            body = self.scene.body(body_id)
            if links is None:
                mesh, n = body.world_mesh(), SURFACE_SAMPLES
            else:
                mesh = trimesh.util.concatenate([body.world_mesh(p) for p in body.parts if p.name in links])
                n = PART_SAMPLES
            pts, _ = trimesh.sample.sample_surface(mesh, n, seed=SURFACE_SEED)
            self._samples[key] = np.asarray(pts, dtype=np.float64)
        return self._samples[key]

    def evidence(self, pose: Pose, camera: Camera, target_id: str, frame: Frame | None = None) -> TargetEvidence:
        """What this view shows of the target and of each of its evidence parts. A ``frame``
        through the camera model or the air (``Frame.clean`` set) is judged in the pixels the
        camera saw: a part is legible only where the perturbation left it (``evidence.survives``)."""
        target = self.scene.target(target_id)
        if frame is None:
            frame = self.render(pose, camera)
        elif frame.seg_body.shape != (camera.height, camera.width):
            raise ValueError("evidence: the frame passed in does not match the camera's size")
        eye = pose.position
        tb = self.body_index(target.body_id)
        # the target alone, so occluders do not hide it; each evidence part alone, so neither
        # occluders nor the target's own parts hide it (a pole through a sign plate occludes it)
        alone = self._isolated_render(tb, pose, camera)

        vis_t = int(np.count_nonzero(frame.seg_body == tb))
        iso_t = int(np.count_nonzero(alone.seg_body == tb))
        unocc_t = min(1.0, vis_t / iso_t) if iso_t else 0.0
        samples = self.surface_samples(target_id)
        completeness = float(np.mean(camera.in_frustum(pose, samples))) if len(samples) else 0.0
        centre = np.asarray(target.centre, dtype=np.float64)
        parts: dict[str, PartEvidence] = {}
        parts_scene, links = self._parts_alone(target)
        parts_alone = parts_scene.render(pose, camera)
        for e in target.evidence:
            bi, pi = self.part_index(e.body_id, e.link)
            vis = int(np.count_nonzero((frame.seg_body == bi) & (frame.seg_link == pi)))
            iso = int(np.count_nonzero(parts_alone.seg_body == links.index((e.body_id, e.link))))
            unocc = min(1.0, vis / iso) if iso else 0.0
            inside = self._samples_of(e.body_id, (e.link, *e.frame_links))
            in_frame = float(np.mean(camera.in_frustum(pose, inside)))
            if e.with_target:
                in_frame = min(in_frame, completeness)
            c = np.asarray(e.centre, dtype=np.float64)
            n = np.asarray(e.normal, dtype=np.float64)
            to_cam = eye - c
            dist = float(np.linalg.norm(to_cam))
            nn = float(np.linalg.norm(n))
            if dist > 0 and nn > 0:
                cosang = float(np.clip(np.dot(n / nn, to_cam / dist), -1.0, 1.0))
                angle = math.degrees(math.acos(cosang))
            else:
                angle = 0.0
            extent = None
            if e.solid:      # the whole object's size in this view: the extent of its projection
                uv, z = camera.project(pose, inside)
                uv = uv[z > camera.near]
                extent = float(np.max(np.ptp(uv, axis=0))) if len(uv) > 1 else 0.0
            shrink = foreshortening(e, to_cam / dist) if dist > 0 else 0.0
            pe = part_evidence(e, camera, vis, unocc, angle, dist, in_frame, shrink, extent)
            if pe.legible and frame.clean is not None:     # the camera saw it, not the clean render
                pe.legible = survives(frame.clean, frame.rgb, (frame.seg_body == bi) & (frame.seg_link == pi))
            parts[e.name] = pe
        return TargetEvidence(
            target_id=target.id,
            in_frustum=bool(camera.in_frustum(pose, centre[None])[0]),
            completeness=completeness, unoccluded=unocc_t, visible_fraction=completeness * unocc_t,
            pixels=vis_t, distance=float(np.linalg.norm(eye - centre)), parts=parts)

    # -- collision -------------------------------------------------------------------------
    @property
    def collision(self) -> CollisionWorld:
        if self._collision is None:
            self._collision = CollisionWorld(self.scene, radius=self.uav_radius)
        return self._collision

    def segment_collides(self, p0, p1, radius: float | None = None) -> bool:
        return self.collision.segment_collides(p0, p1, radius)

    def first_collision(self, points, radius: float | None = None) -> int | None:
        return self.collision.first_collision(points, radius)

    def segment_hit(self, p0, p1, radius: float | None = None) -> str | None:
        """The id of the body a sphere moving from ``p0`` to ``p1`` touches ("ground" for the
        ground), or None."""
        info = self.collision.segment_hit(p0, p1, radius)
        if info is None:
            return None
        return "ground" if info.body_index < 0 else self.scene.bodies[info.body_index].id

    def clearance(self, p) -> float:
        return self.collision.clearance(p)

    # -- lifetime --------------------------------------------------------------------------
    def close(self) -> None:
        for bs in self._isolated.values():
            (bs[0] if isinstance(bs, tuple) else bs).close()
        self._isolated.clear()
        if self._bullet is not None:
            self._bullet.close()
            self._bullet = None

    def __enter__(self) -> "World":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass
