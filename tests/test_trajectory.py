"""Phase 4's flights are flyable: every step within the UAV's limits, the last one included, so
that the closed loop (which clips each command to those limits) can repeat the recorded flight."""
import math

import numpy as np
import pytest

from pipeline.geometry import Pose, wrap_angle
from pipeline.spec import PerturbationSpec, UAVSpec
from pipeline.trajectory import HOVER_FRAMES, perturb_flight, plan_flight
from pipeline.variants import VARIANTS, variants
from train.eval.rollout import Limits

UAV = UAVSpec()
CENTRE = np.array([0.0, 0.0, 0.8])


def _start_end(end_yaw_off_deg: float, end_pitch_deg: float):
    start = Pose(-14.0, 6.0, 9.0, math.atan2(-6.0, 14.0) + math.radians(20.0), math.radians(-25.0))
    # an endpoint aimed at an evidence part, not at the target's centre
    ex, ey, ez = 2.2, -1.1, 1.6
    look = math.atan2(CENTRE[1] - ey, CENTRE[0] - ex)
    return start, Pose(ex, ey, ez, look + math.radians(end_yaw_off_deg), math.radians(end_pitch_deg))


def _assert_flyable(flight, end: Pose, skip=()):
    lim = Limits.from_uav(UAV, 10.0)
    s = np.array([p.state() for p in flight.poses])
    steps = np.linalg.norm(np.diff(s[:, :3], axis=0), axis=1)
    yaw = np.abs(np.diff(np.unwrap(np.arctan2(s[:, 3], s[:, 4]))))
    pitch = np.abs(np.diff(s[:, 5]))
    keep = [k for k in range(len(steps)) if k not in skip]
    assert steps[keep].max() <= lim.step_m + 1e-9
    assert yaw[keep].max() <= lim.yaw_rad + 1e-9
    assert pitch[keep].max() <= lim.gimbal_rad + 1e-9
    # the recorded commands, flown through the closed loop's limits, end on the endpoint's pose
    pose = flight.poses[max(skip, default=-1) + 1]
    for u in flight.commands[max(skip, default=-1) + 1:]:
        pose = lim.apply(pose, u)
    assert np.allclose(pose.state(), end.state(), atol=1e-6)
    assert flight.poses[-1] == end and flight.actions[-1, 6] == 1.0


@pytest.mark.parametrize("yaw_off, pitch", [(0.0, -15.0), (28.0, -15.0), (-25.0, -60.0), (0.0, 10.0)])
def test_a_flight_turns_onto_the_endpoints_aim_within_the_limits(yaw_off, pitch):
    start, end = _start_end(yaw_off, pitch)
    for variant in VARIANTS[:3]:
        _assert_flyable(plan_flight(start, end, CENTRE, UAV, 10.0, variant=variant, yaw_offset=math.radians(20.0)), end)


def test_a_recovery_turns_onto_the_endpoints_aim_within_the_limits():
    start, end = _start_end(25.0, -40.0)
    flight = plan_flight(start, end, CENTRE, UAV, 10.0, yaw_offset=math.radians(20.0))
    for seed in range(5):
        p = perturb_flight(flight, end, CENTRE, UAV, PerturbationSpec(), np.random.default_rng(seed))
        assert p.perturbed_at > 0 and len(p.poses) > HOVER_FRAMES
        # the jolt itself is not flown: from the disturbed pose on, the recovery is
        _assert_flyable(p, end, skip=range(p.perturbed_at))


def test_a_held_altitude_stays_high_until_the_end_and_is_flyable():
    start, end = _start_end(10.0, -30.0)
    linear = plan_flight(start, end, CENTRE, UAV, 10.0, variant=variants("linear")[0], yaw_offset=math.radians(20.0))
    held = plan_flight(start, end, CENTRE, UAV, 10.0, variant=variants("held")[0], yaw_offset=math.radians(20.0))
    _assert_flyable(held, end)
    z = lambda f, share: f.poses[int(share * (len(f.poses) - 1 - HOVER_FRAMES))].z
    # half-way round the held flight has come down by an eighth of the drop, the linear one by about half
    assert z(held, 0.5) > start.z - (start.z - end.z) * 0.25 > z(linear, 0.5)
    assert all(p.z >= end.z - 1e-9 for p in held.poses)
    # a recovery keeps its flight's profile
    p = perturb_flight(held, end, CENTRE, UAV, PerturbationSpec(), np.random.default_rng(0))
    assert p.variant.held
    _assert_flyable(p, end, skip=range(p.perturbed_at))


def test_the_clearance_margin_keeps_a_flight_off_geometry_until_the_last_stretch():
    """A pole 0.5 m beyond the UAV's radius beside the middle of a straight path is cleared with
    no margin but not with a 1 m one; the same pole beside the endpoint is inside the margin's
    2 m taper, and is cleared."""
    import trimesh

    from pipeline.spec import spec_from_dict
    from pipeline.stages.trajectories import keeps_clear
    from pipeline.world.collision import CollisionWorld

    path = np.stack([np.linspace(0.0, 20.0, 41), np.zeros(41), np.full(41, 5.0)], 1)
    margin, plain = spec_from_dict({"trajectory": {"clearance_m": 1.0}}), spec_from_dict({})

    def pole(x):     # 0.4 m across, its near face UAV radius + 0.5 m beside the path
        at = trimesh.transformations.translation_matrix((x, UAV.radius_m + 0.5 + 0.2, 5.0))
        return CollisionWorld(meshes=[trimesh.creation.box((0.4, 0.4, 10.0), at)], ground=False)

    assert keeps_clear(pole(10.0), path, plain) and not keeps_clear(pole(10.0), path, margin)
    assert keeps_clear(pole(19.5), path, margin)
    assert not keeps_clear(pole(10.0), path + [0.0, 0.6, 0.0], plain)   # a touch is a touch


def test_the_variant_named_first_is_tried_first_and_the_rest_keep_their_order():
    names = [v.name for v in variants("held", first="lift6")]
    assert names[0] == "lift6" and names[1:] == [v.name for v in VARIANTS if v.name != "lift6"]
    assert all(v.held for v in variants("held", first="lift6"))
    assert variants("linear", first="") == VARIANTS


def test_a_look_ahead_turns_the_camera_toward_the_way_the_uav_goes_and_back_onto_the_target():
    """Across the target (the orbit's middle) the camera leads toward the direction of travel by
    up to the look-ahead, the target never farther off the axis than that; the flight starts and
    arrives looking as it does without one, and stays flyable, recoveries included."""
    start, end = _start_end(0.0, -15.0)
    plain = plan_flight(start, end, CENTRE, UAV, 10.0, variant=variants("held")[0], yaw_offset=math.radians(20.0))
    ahead = plan_flight(start, end, CENTRE, UAV, 10.0, variant=variants("held", look_ahead_deg=25.0)[0],
                        yaw_offset=math.radians(20.0))
    _assert_flyable(ahead, end)
    assert ahead.poses[0] == plain.poses[0] == start
    P = ahead.positions
    arrived = int(np.flatnonzero(np.linalg.norm(P - end.position, axis=1) < 1e-9)[0])   # then the turn
    bearing = np.arctan2(CENTRE[1] - P[:arrived + 1, 1], CENTRE[0] - P[:arrived + 1, 0])
    off = np.degrees([wrap_angle(p.yaw - b) for p, b in zip(ahead.poses, bearing)])
    travel = np.arctan2(*np.diff(P[:arrived + 1, :2], axis=0).T[::-1])
    mid = range(arrived * 2 // 5, arrived * 3 // 5)
    assert all(np.sign(off[k]) == np.sign(wrap_angle(travel[k] - bearing[k])) for k in mid)
    assert np.abs(off[mid]).max() > 15.0 and np.abs(off).max() <= 25.0 + 1e-6
    assert abs(off[arrived]) < 1e-6 and ahead.poses[-1] == plain.poses[-1] == end
    p = perturb_flight(ahead, end, CENTRE, UAV, PerturbationSpec(), np.random.default_rng(0))
    assert p.variant.look_ahead_deg == 25.0
    _assert_flyable(p, end, skip=range(p.perturbed_at))
