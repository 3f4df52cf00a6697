# Sensitivity of the paper's study to k1 and k3 (issue 5): 3 x 3 points x 150 runs.
# disk-assembly sweep --file sweeps/k-grid.yaml   (writes runs/k-grid/)
study: paper
grid:
  k1: [8, 32, 128]
  k3: [16, 24, 48]
