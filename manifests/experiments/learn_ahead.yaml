# learn.yaml with a look-ahead: the same scenes, targets, starts, endpoints, splits and paths;
# only the camera's yaw differs. Orbiting the target with the camera on it, the UAV flies
# sideways: in learn.yaml's test flights the way it goes is outside the camera's view in two
# steps of three. Here, through the middle of a flight, the camera turns from the target toward
# the way the UAV is going by up to 25 degrees (the target stays in view), and is back on the
# target before the arrival. docs/experiments/closed_loop.md measures it at the largest size.
extends: ../learn.yaml
name: learn_ahead
trajectory:
  look_ahead_deg: 25  # the only difference from learn.yaml: the camera leads toward the way it goes
