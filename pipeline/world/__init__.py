"""The world: procedural and user scenes, rendering, evidence geometry and collision."""
from __future__ import annotations


def build_scene(environment: str, seed: int, scene_id: str, n_targets: int = 1, scene_file: str | None = None):
    """Build a scene: a user scene file when ``scene_file`` is given, else a procedural one."""
    if scene_file:
        from .user_scene import load_scene_file
        return load_scene_file(scene_file, scene_id=scene_id, seed=seed)
    from .environments import generate
    return generate(environment, seed=seed, scene_id=scene_id, n_targets=n_targets)
