# learn.yaml with endpoints that stand farther off: the same scenes, targets, starts and splits;
# every endpoint keeps 0.5 m from all geometry beyond the UAV's radius instead of 0.3 m. A licence
# plate's close-up then stands 1.0 m from it instead of 0.8 m, its glyphs 11 px at 224 px against
# the pixel rule's 9 (the car's and the truck's plates stay legible); a road sign's plate, legible
# only within 0.98 m, can no longer be flown to, and its other evidence is. The own-target
# collisions of learn.yaml's largest models are nearly all against plates, whose endpoints left
# 0.3 m to spare. docs/experiments/closed_loop.md measures it at the largest size.
extends: ../learn.yaml
name: learn_standoff
endpoints:
  clearance_m: 0.5  # the only difference from learn.yaml
