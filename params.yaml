# Parameters of the DVC pipeline (dvc.yaml); `dvc exp run -S KEY=VALUE` changes any of them for
# one experiment, e.g. -S study=smoke, -S simulate.k3=48, -S simulate.starts=5.
study: paper             # a built-in study (`disk-assembly studies`); its outputs go to runs/<study>/

simulate:                # passed to `disk-assembly simulate`; they override the study's own values
  starts: 25             # the first N random starting configurations (the paper: 25)
  k1: 32                 # exponent of gamma in the selection function phi (next-part)
  k2: 4                  # exponent of gamma_m in the mating function phi_m
  k3: 24                 # exponent of gamma in the moving function psi_m
  goal_tol: 0.05         # a part is assembled within this distance of its goal
  switch_budget: 150     # a run ends after this many next-part selections
  variant: corrected     # navigation functions: corrected | printed (beta_m as printed)

notebooks:               # analysis/*.py (see pipeline.analysis.notebook)
  easy_run: ""           # the run drawn like Fig. 3 ("" = chosen from the data)
  hard_run: ""           # the run drawn like Fig. 5 ("" = chosen from the data)
  n_frames: 9            # frames per strip
