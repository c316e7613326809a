"""The world: procedural and user scenes, rendering, evidence geometry and collision.

``build_scene(plan, spec)`` is the one way a scene is made from a spec (the stages, the
evaluation and the scene commands all call it); ``open_world`` makes its World. ``WORLD_READS``
are the spec fields they read: every step that builds the world hashes them into its key.
"""
from __future__ import annotations

WORLD_READS = ("seed", "environments", "hemisphere.min_radius_m", "hemisphere.radius_scale",
               "qa.max_answer_chars", "camera.renderer", "uav.radius_m", "weather")


def build_scene(plan, spec):
    """The scene of a ``ScenePlan``: its user scene file, or the procedural generator of its
    environment, lit under the spec's weather (``scene_weather``). Targets keep the spec's
    hemisphere clear; answers respect its answer limit."""
    if plan.scene_file:
        from .user_scene import load_scene_file
        scene = load_scene_file(plan.scene_file, scene_id=plan.id, seed=plan.seed,
                                max_answer_chars=spec.qa.max_answer_chars)
    else:
        from .environments import generate
        scene = generate(plan.environment, seed=plan.seed, scene_id=plan.id, n_targets=plan.n_targets,
                         hemisphere=spec.hemisphere)
    weather = scene_weather(plan, spec)
    if weather is not None:
        import dataclasses
        scene = dataclasses.replace(scene, lighting=weather.light(scene.lighting))
    return scene


def scene_weather(plan, spec):
    """The weather drawn for the plan's scene from ``spec.weather`` (seeded by the scene's id),
    None when the spec keeps every scene's own."""
    import numpy as np
    from ..spec import derive_seed
    return spec.weather.draw(np.random.default_rng(derive_seed(spec.seed, "weather", plan.id)))


def target_count(plan, spec) -> int:
    """How many targets the plan's scene has (a user scene file says; a generator is told)."""
    return len(build_scene(plan, spec).targets) if plan.scene_file else plan.n_targets


def target_states(spec, scene_ids) -> dict:
    """``{target id: Scene.target_state}`` for every target of the spec's scenes ``scene_ids``;
    ``KeyError`` names a scene the spec does not plan (a real flight's, for one)."""
    plans = {p.id: p for p in spec.scene_plans()}
    out = {}
    for sid in sorted(set(scene_ids)):
        if sid not in plans:
            raise KeyError(sid)
        scene = build_scene(plans[sid], spec)
        out.update({t.id: scene.target_state(t.id) for t in scene.targets})
    return out


def open_world(scene, spec):
    """The scene rendered with the spec's renderer and collided with its UAV's radius."""
    from .simulator import World
    return World(scene, renderer=spec.camera.renderer, uav_radius=spec.uav.radius_m)


def sensor_draw(spec, key: str, attempt: int = 0):
    """The camera model's values for view or episode ``key`` (its ``attempt``-th draw), seeded
    by the spec's seed and the key; None when ``camera.sensor`` is off."""
    import numpy as np
    from ..spec import derive_seed
    return spec.camera.sensor.draw(np.random.default_rng(derive_seed(spec.seed, "sensor", key, attempt)))


def shot(spec, draw, key: str, frame: int, previous=None):
    """Frame ``frame`` of ``key`` through the drawn camera (``previous``: the pose a frame
    earlier, for motion blur), or None without a camera model."""
    if draw is None:
        return None
    from ..spec import derive_seed
    from .sensor import Shot
    return Shot(draw, derive_seed(spec.seed, "sensor-noise", key, frame), previous, 1.0 / spec.output.fps)
