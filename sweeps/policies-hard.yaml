# The hard benchmark (issue 10): N = 8-20, workspace fill 0.044/0.10/0.20, compact or scattered goals,
# 10 instances a cell, every policy that has a chance there and the planner.
# disk-assembly sweep --file sweeps/policies-hard.yaml   (writes runs/policies-hard/; tens of minutes)
study: hard
grid:
  policy: [corrected, annealed, sequenced, routed, planner]
