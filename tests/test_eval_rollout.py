"""The closed loop on its own: UAV limits, stop semantics, step cap, collisions; metrics; --policy parsing."""
import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from depot_scene import make_depot  # noqa: E402

from pipeline.geometry import Camera, Pose  # noqa: E402
from pipeline.spec import UAVSpec  # noqa: E402
from train.eval import EpisodeInfo, EvalPolicy  # noqa: E402
from train.eval.baselines import (BASELINES, ExpertPolicy, PolicyLoadError, RandomPolicy,  # noqa: E402
                                  load_policy)
from annotators.base import PanelScore  # noqa: E402
from train.eval.metrics import aggregate, per_category, summarize  # noqa: E402
from train.eval.rollout import Limits, fly  # noqa: E402

UAV = UAVSpec()
CAM = Camera(48, 48, 70.0)


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    from pipeline.world.simulator import World
    from pipeline.world.user_scene import load_scene_file
    spec = make_depot(tmp_path_factory.mktemp("depot"))
    scene = load_scene_file(str(spec.parent / "depot.yaml"), scene_id="depot-000", seed=1)
    with World(scene, uav_radius=UAV.radius_m) as w:
        yield w


def _info(start: Pose, states=None) -> EpisodeInfo:
    states = np.array([start.state()]) if states is None else states
    return EpisodeInfo(id="e", scene="depot-000", target="depot-000/t0", target_category="car", start=start,
                       expert_states=states, expert_path_length_m=0.0, camera=CAM, uav=UAV, fps=10.0)


class Scripted(EvalPolicy):
    """Flies one fixed command forever; stops on step ``stop_at`` (0-based) if given."""
    needs_image = False

    def __init__(self, command, stop_at=None):
        self.command, self.stop_at = np.asarray(command, float), stop_at

    def act(self, obs):
        stop = np.zeros(10)
        if self.stop_at is not None and obs["step"] <= self.stop_at < obs["step"] + 10:
            stop[self.stop_at - obs["step"]] = 0.9
        return {"commands": np.tile(self.command, (10, 1)), "stop": stop}


def test_limits_clip_each_channel():
    lim = Limits.from_uav(UAV, 10.0)
    p0 = Pose(0, 0, 5, 0.0, math.radians(-88))
    p1 = lim.apply(p0, [30.0, 40.0, 0.0, 2.5, -1.0])
    step = np.linalg.norm(p1.position - p0.position)
    assert step == pytest.approx(UAV.max_speed_mps / 10.0)
    assert (p1.x, p1.y) == pytest.approx((0.4 * 0.6, 0.4 * 0.8))          # direction kept
    assert p1.yaw == pytest.approx(math.radians(UAV.max_yaw_rate_dps) / 10.0)
    assert p1.pitch == pytest.approx(math.radians(UAV.gimbal_range_deg[0]))  # gimbal range
    small = lim.apply(p0, [0.1, 0.0, 0.0, 0.01, 0.01])
    assert small.x == pytest.approx(0.1) and small.yaw == pytest.approx(0.01)
    assert lim.apply(p0, [np.nan] * 5) == p0


def test_stop_is_read_after_its_command(world):
    start = Pose(10.0, 10.0, 6.0, 0.0, -0.3)
    ro = fly(Scripted([0.2, 0, 0, 0, 0], stop_at=3), _info(start), "q", world, None, seed=0, max_steps=100)
    assert ro.end == "stop" and ro.steps == 4
    assert ro.terminal.x == pytest.approx(10.8) and ro.path_length() == pytest.approx(0.8)


def test_step_cap(world):
    ro = fly(Scripted([0.0, 0, 0, 0.05, 0]), _info(Pose(10.0, 10.0, 6.0, 0.0, -0.3)), "q", world, None,
             seed=0, max_steps=25)
    assert ro.end == "step_cap" and ro.steps == 25 and ro.path_length() == 0.0


def test_flying_into_the_ground_collides_and_ends(world):
    start = Pose(10.0, 10.0, 3.0, 0.0, -0.3)
    ro = fly(Scripted([0.0, 0, -1.0, 0, 0]), _info(start), "q", world, None, seed=0, max_steps=200)
    assert ro.collided and ro.end == "collision"
    assert ro.steps < 10                                   # 0.4 m a step from 3 m up
    assert ro.terminal.z >= UAV.radius_m - 1e-9            # the last free pose
    assert world.segment_collides(ro.terminal.position, ro.terminal.position - [0, 0, 0.4])
    assert world.segment_hit(ro.terminal.position, ro.blocked.position) == "ground"


def test_flying_into_a_wall_collides(world):
    # the depot's wall is 0.3 m thick at x = 9, spanning y in [-14, -4]
    start = Pose(5.0, -9.0, 1.5, 0.0, 0.0)
    ro = fly(Scripted([1.0, 0, 0, 0, 0]), _info(start), "q", world, None, seed=0, max_steps=100)
    assert ro.collided and 8.0 < ro.terminal.x + UAV.radius_m < 9.0
    hit = world.segment_hit(ro.terminal.position, ro.blocked.position)
    assert next(b.kind for b in world.scene.bodies if b.id == hit) == "wall"
    assert world.segment_hit(start.position, ro.terminal.position) is None


def test_expert_replays_states_exactly(world):
    poses = [Pose(10.0 + 0.3 * k, 10.0, 6.0, 0.01 * k, -0.3) for k in range(23)]
    info = _info(poses[0], np.array([p.state() for p in poses]))
    ro = fly(ExpertPolicy(), info, "q", world, None, seed=0, max_steps=1000)
    assert ro.end == "stop" and ro.steps == 22
    assert np.allclose([p.state() for p in ro.poses], info.expert_states)


def test_random_is_seeded():
    info = _info(Pose(0, 0, 5, 0, 0))
    a, b = RandomPolicy(), RandomPolicy()
    a.reset(info, "q", 7)
    b.reset(info, "q", 7)
    obs = {"step": 0}
    x, y = a.act(obs), b.act(obs)
    assert np.array_equal(x["commands"], y["commands"]) and np.array_equal(x["stop"], y["stop"])
    b.reset(info, "q", 8)
    assert not np.array_equal(x["commands"], b.act(obs)["commands"])
    assert np.linalg.norm(x["commands"][0, :3]) <= UAV.max_speed_mps / 10.0


def test_load_policy():
    for name, cls in BASELINES.items():
        assert type(load_policy(name)) is cls
    assert load_policy("mine=random").name == "mine"
    p = load_policy("test_eval_rollout:Scripted".replace("Scripted", "Plain"))
    assert isinstance(p, Plain) and p.name == "Plain"
    with pytest.raises(PolicyLoadError, match="not an EvalPolicy subclass"):
        load_policy("math:sqrt")
    with pytest.raises(PolicyLoadError, match="cannot import"):
        load_policy("no_such_module_xyz:Policy")
    with pytest.raises(PolicyLoadError, match="not a baseline"):
        load_policy("randm")


class Plain(EvalPolicy):
    needs_image = False

    def act(self, obs):
        return {"commands": np.zeros((0, 5)), "stop": np.zeros(0)}


def _rec(detected, score, collided=False, dist=2.0, path=10.0, cat="Text Recognition", incomplete=False,
         legible=True, endpoint=1.0):
    """An item as ``evaluate`` records it; ``score=None``: its panel could not score it."""
    ps = PanelScore(mean=0.0 if score is None else score, failed=["j: no score"] if incomplete else [])
    return {"detected": detected, "score": ps.value, "correct": ps.correct, "scored": ps.scored,
            "panel_incomplete": ps.incomplete, "collided": collided, "distance_m": dist,
            "path_length_m": path, "category": cat, "evidence_legible": legible, "endpoint_distance_m": endpoint}


def test_metrics_as_the_paper_defines_them():
    recs = [_rec(True, 5.0), _rec(True, 4.0), _rec(False, 5.0, dist=6.0), _rec(True, 1.0, collided=True, path=0.0,
                                                                           endpoint=5.0)]
    s = summarize(recs)
    assert s["de"] == pytest.approx(2.0)     # the mean terminal distance to the recorded endpoint
    assert s["tdr"] == 75.0 and s["dt"] == pytest.approx(3.0) and s["atl"] == pytest.approx(7.5)
    assert s["qas"] == pytest.approx(3.75)
    assert s["qac"] == 50.0                  # 4.0 is not > 4
    assert s["ssr"] == 25.0                  # detected AND correct
    assert s["ssr_evidence"] == 25.0
    grounded = summarize([_rec(True, 5.0), _rec(True, 5.0, legible=False), _rec(True, 1.0)])
    assert grounded["ssr"] == pytest.approx(200 / 3) and grounded["ssr_evidence"] == pytest.approx(100 / 3)
    assert s["collision_rate"] == 25.0
    blind = summarize(recs, navigates=False)
    assert blind["tdr"] is None and blind["ssr"] is None and blind["qac"] == 50.0
    # an unscored item stays in the denominator, as score 1 and not correct
    unscored = summarize([_rec(True, None, incomplete=True), _rec(True, 5.0, incomplete=True), _rec(True, 5.0)])
    assert unscored["unscored"] == 1 and unscored["panel_incomplete"] == 2
    assert unscored["qas"] == pytest.approx(11 / 3) and unscored["qac"] == pytest.approx(200 / 3)
    assert unscored["ssr"] == pytest.approx(200 / 3)
    cats = per_category([_rec(True, None, cat="A"), _rec(True, 5.0, cat="A")])
    assert cats["A"]["qas"] == 3.0 and cats["A"]["qac"] == 50.0 and cats["A"]["unscored"] == 1
    agg = aggregate([{"tdr": 50.0, "unscored": 1, "panel_incomplete": 2}, {"tdr": 100.0, "unscored": 0,
                                                                          "panel_incomplete": 1}])
    assert agg["tdr"]["mean"] == 75.0 and agg["tdr"]["std"] == pytest.approx(math.sqrt(1250.0))
    assert agg["dt"] is None and agg["unscored"] == 1 and agg["panel_incomplete"] == 3


def test_checkpoint_flight_options_parse_and_refuse_bad_fields():
    from train.eval.baselines import PolicyLoadError, infer_overrides
    assert infer_overrides("execute=5@stop_threshold=0.5", "x") == {"execute": 5, "stop_threshold": 0.5}
    assert infer_overrides("", "x") == {}
    for bad in ("execute", "speed=3", "execute=fast"):
        with pytest.raises(PolicyLoadError, match="--policy 'x'"):
            infer_overrides(bad, "x")
