# Random problems beyond the paper: graded by part count and by the packing density of the
# goal (see pipeline/model/generator.py). Used by the policy comparison (issue 6).
name: generated
description: >-
  Random instances, N = 4 to 12 parts of radii 2.5-5, goal packing densities 0.25-0.45,
  3 instances per cell; workspace sized so the parts cover 4.4 % of it, as in the paper.
robot: {radius: 3.0}
generate:
  n_parts: [4, 6, 8, 10, 12]
  radius: [2.5, 5.0]
  density: [0.25, 0.35, 0.45]
  instances: 3
  seed: 2026
  fill: 0.044
params:
  k1: 32
  k2: 4
  k3: 24
  goal_tol: 0.05
  switch_budget: 300
