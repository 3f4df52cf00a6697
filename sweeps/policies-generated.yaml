# Every policy on the generated instances: N = 4..12, goal densities 0.25-0.45 (issue 6).
# disk-assembly sweep --file sweeps/policies-generated.yaml   (writes runs/policies-generated/)
study: generated
grid:
  policy: [corrected, printed, bounded, clear-path, farthest, round-robin, nearest, annealed, clear-greedy, sequenced, routed, planner]
