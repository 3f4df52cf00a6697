# The study end to end: simulate -> log (Rerun recordings) and simulate -> analyse -> figures.
# `dvc repro` rebuilds whatever is missing or out of date (no remote needed); parameters are in
# params.yaml. Commands run as `python -m pipeline ...` so they always use this checkout's code,
# and every stage depends on the whole package (`pipeline`, minus __pycache__ via .dvcignore): a
# code change re-runs the stages (about 20 s for the paper study), none can be missed, and as the
# simulation is deterministic, unchanged results leave the later stages' inputs unchanged.
#
# What is tracked how:
# - simulate's tables (runs/<study>/*.parquet, states/) and analyse's outputs: DVC-cached, git-ignored
#   (under runs/), rebuilt by `dvc repro` on a fresh clone (the simulation is deterministic, so the
#   hashes in dvc.lock come out the same and git stays clean).
# - recordings (runs/<study>/recordings/*.rrd): not byte-reproducible, so NOT declared: no stage
#   depends on them and DVC neither caches nor hashes them. The log stage's declared output is the
#   manifest recordings.txt: each recording's name and the digests of the tables it was built from
#   (its `source` property), written by `log --manifest` from the recordings themselves. It is
#   reproducible (a fresh clone rebuilds the recordings, and dvc.lock does not change), and it
#   differs between experiments, so after an experiment the stage is out of date until its
#   recordings are rebuilt. `persist: true` keeps DVC from restoring the stage from its run cache
#   (DVC never uses the run cache for a stage with a persistent output): a restore would bring back
#   the manifest of the committed parameters but not the recordings it describes.
# - the notebooks' figures and the comparison (analysis/figures, analysis/results): cache: false,
#   committed to git, so the README shows them without running anything.
stages:
  simulate:
    cmd: >-
      python -m pipeline simulate --study ${study} --out runs/${study} --starts ${simulate.starts} --no-record -q
      --set k1=${simulate.k1} --set k2=${simulate.k2} --set k3=${simulate.k3}
      --set goal_tol=${simulate.goal_tol} --set switch_budget=${simulate.switch_budget}
      --set variant=${simulate.variant}
    deps:
      - pipeline
    params:
      - study
      - simulate
    outs:
      - runs/${study}/study.json
      - runs/${study}/runs.parquet
      - runs/${study}/bodies.parquet
      - runs/${study}/events.parquet
      - runs/${study}/states

  log:
    cmd: >-
      rm -rf runs/${study}/recordings && python -m pipeline log runs/${study} -q
      --manifest runs/${study}/recordings.txt
    deps:
      - pipeline
      - runs/${study}/runs.parquet
      - runs/${study}/bodies.parquet
      - runs/${study}/events.parquet
      - runs/${study}/states
    outs:
      - runs/${study}/recordings.txt:
          cache: false
          persist: true  # not restorable from the run cache (see the top of this file)

  analyse:
    cmd: python -m pipeline analyse runs/${study} --out runs/${study}/analysis -q  # `make reproduce` prints the summary
    deps:
      - pipeline
      - runs/${study}/runs.parquet
      - runs/${study}/bodies.parquet
      - runs/${study}/events.parquet
      - runs/${study}/states
    params:
      - study
    outs:
      - runs/${study}/analysis/summary.parquet
      - runs/${study}/analysis/trends.csv
      - runs/${study}/analysis/failures.csv
      - runs/${study}/analysis/figures
    metrics:
      - runs/${study}/analysis/metrics.json
    plots:
      - runs/${study}/analysis/summary.csv

  notebooks:
    cmd: >-
      python -m pipeline.analysis.notebook
      analysis/difficulty.py analysis/frame_strips.py analysis/paper_comparison.py
    deps:
      - analysis/difficulty.py
      - analysis/frame_strips.py
      - analysis/paper_comparison.py
      - pipeline
      - runs/${study}/runs.parquet
      - runs/${study}/bodies.parquet
      - runs/${study}/events.parquet
      - runs/${study}/states
    params:
      - study
      - notebooks
    outs:  # file by file: other notebooks write into analysis/figures too
      - analysis/figures/fig6_npl.png:
          cache: false
      - analysis/figures/fig7_rpl.png:
          cache: false
      - analysis/figures/fig8_switches.png:
          cache: false
      - analysis/figures/fig9_pi.png:
          cache: false
      - analysis/figures/fig9b_pi_budget.png:
          cache: false
      - analysis/figures/success_rate.png:
          cache: false
      - analysis/figures/figs6-9.png:
          cache: false
      - analysis/figures/frames_easiest.png:
          cache: false
      - analysis/figures/frames_hardest.png:
          cache: false
      - analysis/figures/frames_worst.png:
          cache: false
      - analysis/results/paper_comparison.md:
          cache: false
      - analysis/results/paper_comparison.csv:
          cache: false

# `dvc plots show` (writes dvc_plots/index.html; --json for the data): the summary per goal
# against destination log10 beta (the paper's Figs. 6-9 and the success rate), and the PNGs.
plots:
  - success_rate:
      template: linear
      x: log10_beta
      y:
        runs/${study}/analysis/summary.csv: [success_rate, success_lo, success_hi]
      x_label: destination log10 beta (smaller = harder)
      y_label: success rate
  - npl:
      template: linear
      x: log10_beta
      y:
        runs/${study}/analysis/summary.csv: [npl_mean, npl_std]
      x_label: destination log10 beta (smaller = harder)
      y_label: npl (Fig. 6)
  - rpl:
      template: linear
      x: log10_beta
      y:
        runs/${study}/analysis/summary.csv: [rpl_mean, rpl_std]
      x_label: destination log10 beta (smaller = harder)
      y_label: rpl (Fig. 7)
  - switches:
      template: linear
      x: log10_beta
      y:
        runs/${study}/analysis/summary.csv: [switches_mean, switches_std]
      x_label: destination log10 beta (smaller = harder)
      y_label: switches (Fig. 8)
  - positioning_inaccuracy:
      template: linear
      x: log10_beta
      y:
        runs/${study}/analysis/summary.csv: [pi_mean, pi_budget_mean]
      x_label: destination log10 beta (smaller = harder)
      y_label: pi final / after 3 switches per part (Fig. 9)
  - analysis/figures/figs6-9.png
  - analysis/figures/frames_easiest.png
  - analysis/figures/frames_hardest.png
  - analysis/figures/frames_worst.png
