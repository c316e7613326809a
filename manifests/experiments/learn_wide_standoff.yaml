# learn_wide.yaml with learn_standoff.yaml's endpoints: twice learn.yaml's scenes, and every
# endpoint keeps 0.5 m from all geometry beyond the UAV's radius instead of 0.3 m. On learn_wide
# the largest models' own-target collisions are against licence plates whose endpoints left 0.3 m
# to spare, which learn_standoff took away on learn.yaml's targets. It builds past the hour on 2
# cores (`fgeqa plan` gives its cost), so it is a variant; docs/experiments/closed_loop.md measures it.
extends: learn_wide.yaml
name: learn_wide_standoff
endpoints:
  clearance_m: 0.5  # the only difference from learn_wide.yaml
