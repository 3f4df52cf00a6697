# A two-goal, three-start version of the paper study: for tests and quick checks.
name: smoke
description: Two of the paper's goals (easiest and hardest) with three random starts.
workspace: {xmin: 0, xmax: 80, ymin: 0, ymax: 80}
robot: {radius: 3.0, start: [4.0, 76.0]}
radii: [2.5, 3.0, 3.5, 4.0, 4.5, 5.0]
goals:
  packing: rows
  centre: [40.0, 40.0]
  log10_beta: {a: 57.11, f: 48.94}
starts:
  count: 3
  seed: 1995
  margin: 1.0
params:
  k1: 32
  k2: 4
  k3: 24
  goal_tol: 0.05
  switch_budget: 150
