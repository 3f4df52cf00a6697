# The graded hard benchmark of issue 10: part count x workspace fill x goal layout.
# compact: the goals a cluster at goal density 0.35 in the middle (as the generated study);
# scattered: the goals uniform over the workspace, as rearrangement benchmarks use.
# The workspace is sized so the parts cover exactly the given fraction of it.
name: hard
description: >-
  Random instances, N = 8 to 20 parts of radii 2.5-5, workspace fill 0.044 (the paper's),
  0.10 and 0.20, goals compact (density 0.35) or scattered; 10 instances per cell, 240 runs.
robot: {radius: 3.0}
generate:
  n_parts: [8, 12, 16, 20]
  radius: [2.5, 5.0]
  density: 0.35
  fill: [0.044, 0.10, 0.20]
  layout: [compact, scattered]
  instances: 10
  seed: 2026
params:
  k1: 32
  k2: 4
  k3: 24
  goal_tol: 0.05
  switch_budget: 300
