# The paper's simulation study (Bozma & Koditschek 1995, section 3.1).
# Six parts, six goal assemblies of increasing difficulty (decreasing destination log10 beta),
# 25 random initial configurations shared by every goal. Robot starts in the upper-left corner.
name: paper
description: >-
  Six disk parts (radii 2.5-5.0), robot radius 3, an 80 x 80 workspace; goals a-f are one
  compact packing scaled to the paper's destination log10 beta; 25 shared random starts.
workspace: {xmin: 0, xmax: 80, ymin: 0, ymax: 80}
robot: {radius: 3.0, start: [4.0, 76.0]}
radii: [2.5, 3.0, 3.5, 4.0, 4.5, 5.0]
goals:
  packing: rows          # rows | ring (see pipeline.model.paper.base_packing)
  centre: [40.0, 40.0]
  log10_beta: {a: 57.11, b: 55.88, c: 54.48, d: 52.88, e: 50.97, f: 48.94}
starts:
  count: 25              # initial configurations, the same for every goal
  seed: 1995             # configuration i is drawn with seed + i
  margin: 1.0            # smallest gap between any two bodies (and to the walls) at the start
params:
  k1: 32
  k2: 4
  k3: 24
  goal_tol: 0.05
  switch_budget: 150
