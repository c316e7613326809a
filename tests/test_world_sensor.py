"""The camera model, the weather, the wind and the condition table: each effect does what its
physics says, every effect off leaves the pixels alone, bad ranges are refused by name."""
from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pipeline.conditions import TABLE, Condition, ConditionError, parse
from pipeline.geometry import Camera, Pose
from pipeline.spec import SpecError, load_spec, spec_from_dict
from pipeline.wind import Gusts, WindSpec, dryden_scales
from pipeline.world.sensor import (Fog, SensorDraw, SensorSpec, Shot, Sun, blur_flow, develop, to_linear)
from pipeline.world.weather import Weather, WeatherSpec, sun_colour
from pipeline.world.scene import Lighting

ROOT = Path(__file__).resolve().parent.parent
CAM = Camera(64, 64, 70.0)
POSE = Pose(0.0, 0.0, 5.0, 0.0, 0.0)


def flat(level: int, size: int = 64) -> np.ndarray:
    return np.full((size, size, 3), level, dtype=np.uint8)


def far(size: int = 64, d: float = 250.0) -> np.ndarray:
    return np.full((size, size), d, dtype=np.float32)


# -- off means off ------------------------------------------------------------------------------

def test_no_shot_no_fog_returns_the_render_itself():
    rgb = np.random.default_rng(0).integers(0, 256, (64, 64, 3), dtype=np.uint8)
    assert develop(rgb, far(), CAM, POSE) is rgb
    assert SensorSpec().draw(np.random.default_rng(0)) is None
    assert WeatherSpec().draw(np.random.default_rng(0)) is None
    assert not WindSpec().enabled


def test_a_neutral_draw_round_trips_the_pixels():
    """Through linear light and back with nothing applied: the same bytes (the LUTs invert)."""
    rgb = np.arange(256, dtype=np.uint8).repeat(3).reshape(16, 16, 3)
    out = develop(rgb, far(16), Camera(16, 16), POSE, Shot(SensorDraw(), 0))
    assert np.array_equal(out, rgb)


# -- each effect as physics says ----------------------------------------------------------------

def _noise_var(level: int, draw: SensorDraw) -> float:
    out = develop(flat(level, 128), far(128), Camera(128, 128), POSE, Shot(draw, 1))
    return float(np.var(to_linear(out)))


def test_shot_noise_variance_grows_with_the_signal_and_read_noise_does_not():
    shot = SensorDraw(shot_noise=0.004)
    v = [_noise_var(level, shot) for level in (60, 120, 200)]
    lin = [float(to_linear(np.uint8(level))) for level in (60, 120, 200)]
    assert v[0] < v[1] < v[2]
    # variance proportional to the signal (within the quantisation of 8-bit sRGB)
    ratio = [vi / (0.004 * li) for vi, li in zip(v, lin)]
    assert all(0.7 < r < 1.3 for r in ratio), ratio
    read = SensorDraw(read_noise=0.02)
    r = [_noise_var(level, read) for level in (120, 200)]
    assert abs(r[0] - r[1]) / r[1] < 0.25
    assert all(0.6 * 0.02 ** 2 < x < 1.4 * 0.02 ** 2 for x in r)


def test_noise_is_seeded():
    d = SensorDraw(read_noise=0.02)
    a = develop(flat(100), far(), CAM, POSE, Shot(d, 5))
    b = develop(flat(100), far(), CAM, POSE, Shot(d, 5))
    c = develop(flat(100), far(), CAM, POSE, Shot(d, 6))
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_exposure_scales_linear_light_and_clips_at_white():
    out = develop(flat(100), far(), CAM, POSE, Shot(SensorDraw(exposure_ev=1.0), 0))
    assert to_linear(out)[0, 0, 0] == pytest.approx(2 * to_linear(np.uint8(100)), rel=0.02)
    hot = develop(flat(200), far(), CAM, POSE, Shot(SensorDraw(exposure_ev=2.0), 0))
    assert (hot == 255).all()
    soft = develop(flat(200), far(), CAM, POSE, Shot(SensorDraw(exposure_ev=0.5, highlight_knee=0.5), 0))
    assert 200 < soft[0, 0, 0] < 255       # the shoulder rolls off short of the clip


def test_fog_approaches_the_sky_colour_with_depth():
    air = Fog(50.0, (0.8, 0.8, 0.8))
    rgb = flat(20)
    depth = np.tile(np.linspace(0.05, 240.0, 64, dtype=np.float32), (64, 1))
    out = develop(rgb, depth, CAM, POSE, air=air).astype(int)[0, :, 0]
    assert all(np.diff(out) >= 0) and out[0] < 40 and out[-1] >= 203
    # Koschmieder: at the visibility the contrast left is 2%
    x = float(np.interp(50.0, depth[0], np.arange(64)))
    lin = to_linear(develop(rgb, np.full((64, 64), 50.0, np.float32), CAM, POSE, air=air))[0, 0, 0]
    j, a = to_linear(np.uint8(20)), to_linear(np.uint8(204))
    assert (lin - a) / (j - a) == pytest.approx(0.02, abs=0.01), x


def test_blur_follows_the_cameras_motion():
    """A sideways move blurs a vertical stripe across, never along it."""
    rgb = flat(30)
    rgb[:, 30:34] = 230
    depth = far(d=4.0)
    pose = Pose(0.0, 0.0, 5.0, 0.0, 0.0)
    earlier = Pose(0.0, 0.3, 5.0, 0.0, 0.0)           # 0.3 m to the left (y is left when yaw is 0)
    dx, dy = blur_flow(depth, CAM, pose, earlier)
    # seen from further left, every point at 4 m sat 0.3 / 4 * f pixels further right
    assert np.allclose(dx, 0.3 / 4.0 * CAM.focal_px, rtol=1e-3) and np.abs(dy).max() < 1e-3
    out = develop(rgb, depth, CAM, pose, Shot(SensorDraw(shutter_s=0.1), 0, earlier, 0.1))
    row = out[32, :, 0].astype(int)
    assert (row[27:30] > 40).all() and (row[:26] < 40).all() and (row[35:] < 40).all()  # smeared one way, as far as the flow
    assert np.array_equal(out[:, 31, 0], np.full(64, out[0, 31, 0]))  # nothing changes down the stripe
    still = develop(rgb, depth, CAM, pose, Shot(SensorDraw(shutter_s=0.1), 0, pose, 0.1))
    assert np.array_equal(still, rgb)


def test_blur_of_a_turn_does_not_depend_on_depth():
    near, farther = blur_flow(far(d=3.0), CAM, POSE, Pose(0, 0, 5.0, 0.05, 0.0)), \
        blur_flow(far(d=200.0), CAM, POSE, Pose(0, 0, 5.0, 0.05, 0.0))
    assert np.allclose(near[0], farther[0], atol=0.05)
    assert abs(float(near[0][32, 32])) == pytest.approx(CAM.focal_px * math.tan(0.05), rel=0.05)


def test_vignetting_darkens_the_corners_by_the_loss():
    out = to_linear(develop(flat(150), far(), CAM, POSE, Shot(SensorDraw(vignetting=0.4), 0)))
    centre, corner = out[32, 32, 0], out[0, 0, 0]
    assert corner / centre == pytest.approx(0.6, abs=0.03)


def test_flare_where_the_sun_is_and_only_there():
    d = SensorDraw(flare=1.0)
    ahead = Sun((1.0, 0.15, 0.12))            # a little left of and above the axis (yaw 0 looks along +x)
    behind = Sun((-1.0, 0.0, 0.3))
    base = flat(60)
    lit = develop(base, far(), CAM, POSE, Shot(d, 0), sun=ahead).astype(int)
    assert lit.mean() > base.mean() + 10
    u = int(round(32 - CAM.focal_px * 0.15)), int(round(32 - CAM.focal_px * 0.12))
    assert lit[u[1], u[0], 0] >= lit[63, 63, 0]
    assert np.array_equal(develop(base, far(), CAM, POSE, Shot(d, 0), sun=behind), base)
    # the same sun behind a wall: glare, but no glow
    hidden = develop(base, far(d=10.0), CAM, POSE, Shot(d, 0), sun=ahead).astype(int)
    assert base.mean() < hidden.mean() < lit.mean()


def test_jpeg_quality_loses_detail():
    rgb = np.random.default_rng(1).integers(0, 256, (64, 64, 3), dtype=np.uint8)
    q10 = develop(rgb, far(), CAM, POSE, Shot(SensorDraw(jpeg_quality=10), 0))
    q95 = develop(rgb, far(), CAM, POSE, Shot(SensorDraw(jpeg_quality=95), 0))
    err = lambda x: float(np.abs(x.astype(int) - rgb).mean())  # noqa: E731
    assert err(q10) > err(q95) > 0


def test_draws_are_seeded_and_recorded_within_the_ranges():
    spec = SensorSpec(read_noise=(0.01, 0.02), jpeg_quality=(60, 90))
    a = spec.draw(np.random.default_rng(3))
    assert a == spec.draw(np.random.default_rng(3))
    assert 0.01 <= a.read_noise <= 0.02 and 60 <= a.jpeg_quality <= 90 and a.shot_noise == 0.0
    assert set(a.record()) == {"exposure_ev", "highlight_knee", "shot_noise", "read_noise", "shutter_s",
                               "flare", "vignetting", "jpeg_quality"}


# -- weather ------------------------------------------------------------------------------------

def test_sun_colour_is_white_at_6500k_and_warm_below():
    assert sun_colour(6500.0) == pytest.approx((1.0, 1.0, 1.0))
    r, g, b = sun_colour(2500.0)
    assert r == 1.0 and r > g > b


def test_weather_sets_the_sun_and_overcast_softens():
    lit = Lighting()
    w = Weather(sun_elevation_deg=30.0, sun_azimuth_deg=90.0, overcast=0.8)
    out = w.light(lit)
    assert out.sun_direction == pytest.approx((0.0, math.cos(math.radians(30)), 0.5), abs=1e-9)
    assert not out.shadows and out.diffuse < lit.diffuse and out.ambient > lit.ambient
    dusk = Weather(sun_elevation_deg=3.0).light(lit)
    assert dusk.diffuse < 0.15 * lit.diffuse and dusk.sky_color[0] > dusk.sky_color[2]
    assert Weather(fog_visibility_m=40.0).light(lit).fog_visibility_m == 40.0


# -- wind ---------------------------------------------------------------------------------------

def test_dryden_scales_follow_mil_f_8785c():
    (lu, lv, lw), (su, sv, sw) = dryden_scales(20 * 0.3048, 10.0)
    assert lw == pytest.approx(20 * 0.3048)
    k = 0.177 + 0.000823 * 20
    assert lu == pytest.approx(20 / k ** 1.2 * 0.3048) and lv == lu
    assert sw == pytest.approx(1.0) and su == pytest.approx(1.0 / k ** 0.4) and sv == su


def test_gusts_are_seeded_and_have_drydens_intensity():
    spec = WindSpec(speed_mps=(8.0, 8.0))
    a, b = Gusts(spec, 11, 10.0), Gusts(spec, 11, 10.0)
    g = np.array([a.gust(6.096) for _ in range(20000)])
    assert np.array_equal(g[:50], np.array([b.gust(6.096) for _ in range(50)]))
    _, (su, _, sw) = dryden_scales(6.096, 8.0)
    # one long run: the along and vertical components have the table's standard deviations
    c, s = math.cos(a.direction), math.sin(a.direction)
    along = g[:, 0] * c + g[:, 1] * s
    assert np.std(along) == pytest.approx(su, rel=0.25)
    assert np.std(g[:, 2]) == pytest.approx(sw, rel=0.15)
    # the vertical gust decorrelates over about L_w / V: far faster than the along-wind one
    def corr(x, lag):
        return float(np.corrcoef(x[:-lag], x[lag:])[0, 1])
    assert corr(g[:, 2], 10) < corr(along, 10)


def test_push_is_bounded_jitter_that_grows_with_the_wind():
    def spread(w20):
        gusts = Gusts(WindSpec(speed_mps=(w20, w20)), 3, 10.0)
        p = Pose(0.0, 0.0, 6.0, 0.0, 0.0)
        d = [np.linalg.norm(gusts.push(p).position - p.position) for _ in range(600)]
        return float(np.mean(d))
    assert 0 < spread(3.0) < spread(10.0) < 0.5


# -- the spec and the condition names -----------------------------------------------------------

@pytest.mark.parametrize("data,field", [
    ({"camera": {"sensor": {"read_noise": [-0.1, 0.1]}}}, "camera.sensor.read_noise"),
    ({"camera": {"sensor": {"shot_noise": [0.2, 0.1]}}}, "camera.sensor.shot_noise"),
    ({"camera": {"sensor": {"jpeg_quality": [0, 50]}}}, "camera.sensor.jpeg_quality"),
    ({"weather": {"fog_visibility_m": [0, 100]}}, "weather.fog_visibility_m"),
    ({"weather": {"sun_elevation_deg": [10]}}, "weather.sun_elevation_deg"),
    ({"weather": {"overcast": [0.5, 1.5]}}, "weather.overcast"),
    ({"uav": {"wind": {"speed_mps": [-2, 3]}}}, "uav.wind.speed_mps"),
    ({"camera": {"sensor": {"blur": [0, 1]}}}, "camera.sensor.blur"),
])
def test_bad_ranges_are_refused_by_file_and_field(data, field):
    with pytest.raises(SpecError) as e:
        spec_from_dict(data, source="bad.yaml")
    assert str(e.value).startswith(f"bad.yaml: {field}")


def test_a_bad_spec_writes_nothing(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("extends: " + str(ROOT / "manifests" / "smoke.yaml") + "\nweather: {fog_visibility_m: [0, 50]}\n")
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "pipeline.cli", "run", str(bad), "--out", str(out)],
                       cwd=ROOT, capture_output=True, text=True)
    assert r.returncode != 0 and "weather.fog_visibility_m" in r.stderr and str(bad) in r.stderr
    assert not out.exists()


def test_conditions_parse_and_refuse():
    assert parse("fog:2,noise") == [Condition("fog", 2), Condition("noise", 3)]
    with pytest.raises(ConditionError, match="unknown condition 'smog'"):
        parse("fog,smog:2")
    with pytest.raises(ConditionError, match="severity must be 1-5"):
        parse("fog:6")
    with pytest.raises(ConditionError, match="integer"):
        parse("fog:x")


def test_a_conditions_file(tmp_path):
    f = tmp_path / "suite.yaml"
    f.write_text("conditions: [clean, 'dusk:4', wind]\n")
    assert [c.label for c in parse(str(f))] == ["clean", "dusk:4", "wind:3"]
    f.write_text("conditions: [haze]\n")
    with pytest.raises(ConditionError, match=r"suite.yaml: conditions\[0\]: unknown condition 'haze'"):
        parse(str(f))


def test_every_condition_at_every_severity_makes_a_valid_spec():
    spec = load_spec(ROOT / "manifests" / "smoke.yaml")
    for name in TABLE:
        for s in range(1, 6):
            out = Condition(name, s).apply(spec)
            spec_from_dict({k: v for k, v in out.to_dict().items()}, base_dir=str(ROOT / "manifests"))
            assert (out == spec) == (name == "clean")


def test_learn_randomized_randomises_learn_yamls_scenes():
    base = load_spec(ROOT / "manifests" / "learn.yaml")
    rnd = load_spec(ROOT / "manifests" / "experiments" / "learn_randomized.yaml")
    assert [(p.id, p.seed) for p in rnd.scene_plans()] == [(p.id, p.seed) for p in base.scene_plans()]
    assert rnd.camera.sensor.enabled and rnd.weather.enabled and rnd.uav.wind.enabled
    assert (Path(rnd.base_dir) / rnd.generic_vqa.json).resolve() == (Path(base.base_dir) / base.generic_vqa.json).resolve()
    assert rnd.splits == base.splits and rnd.trajectory == base.trajectory


def test_learn_randomized_still_is_learn_randomized_without_wind():
    rnd = load_spec(ROOT / "manifests" / "experiments" / "learn_randomized.yaml")
    still = load_spec(ROOT / "manifests" / "experiments" / "learn_randomized_still.yaml")
    assert not still.uav.wind.enabled
    assert dataclasses.replace(still, name=rnd.name, uav=rnd.uav) == rnd
