# Every policy on the paper's 150 instances (issue 6).
# disk-assembly sweep --file sweeps/policies-paper.yaml   (writes runs/policies-paper/)
study: paper
grid:
  policy: [corrected, printed, bounded, clear-path, farthest, round-robin, nearest, annealed, clear-greedy, sequenced, routed, planner]
