# learn.yaml's scenes, targets, starts and splits with the camera, the light, the air and the wind
# randomised (domain randomisation, docs/robustness.md): each scene draws its sun, colour
# temperature, cloud and haze; each episode its camera (exposure, tone, noise, shutter, flare,
# vignetting, JPEG) and its wind (Dryden gusts at W20 up to 8 m/s, the recorded states the poses
# flown). The ranges reach about severity 3 of each condition of pipeline/conditions.py, so a
# model trained here is flown through the suite at severities it has seen and beyond.
#
# Paths in a spec resolve against the folder of the spec named on the command line, this one:
# learn.yaml's generic_vqa paths are restated from here.
extends: ../learn.yaml
name: learn_randomized
weather:
  sun_elevation_deg: [5, 75]          # dusk to midday
  sun_azimuth_deg: [-180, 180]
  colour_temperature_k: [3000, 7500]
  overcast: [0.0, 0.7]
  fog_visibility_m: [80, 2000]        # haze to light fog
camera:
  sensor:
    exposure_ev: [-1.0, 1.6]
    highlight_knee: [0.75, 1.0]
    shot_noise: [0.0, 0.003]
    read_noise: [0.0, 0.012]
    shutter_s: [0.0, 0.05]
    flare: [0.0, 0.9]
    vignetting: [0.0, 0.35]
    jpeg_quality: [60, 95]
uav:
  wind:
    speed_mps: [0.0, 8.0]
