# Dask settings for a cluster that runs many short CPU-bound runs (issue 12, benchmarks/scale.md).
#
# A Dask worker's event loop wakes up for its own bookkeeping many times a second: the statistical
# profiler every 10 ms (it walks the stack of the running task, and must take the GIL from it to do
# so), the event loop's latency probe every 20 ms, the system monitor every 500 ms. The scheduler
# and the nanny run the latency probe and the monitor too. On a machine where the cluster shares the
# cores with the runs, that time comes out of the runs. On 2 cores, over a 600-run sweep, these
# settings cut each nanny's CPU from 0.16-0.20 s to 0.00-0.01 s and the scheduler's by about a
# quarter, and the sweep's median time against the local pool's from 1.13-1.24x to 1.07-1.18x
# (seven sets of alternating rounds on 2026-12-21, four of them with a slower memory monitor too;
# lower in six, tied in one: benchmarks/scale.md). What is given up: the dashboard's profile tab,
# and coarser system plots and "event loop unresponsive" warnings.
#
# The local Dask cluster of `--executor dask` (no --scheduler) uses them by itself. For a cluster you
# start yourself, give the scheduler and every worker this file: DASK_CONFIG=/path/to/this/dask.yaml
# (or copy it into ~/.config/dask/), e.g. `DASK_CONFIG=pipeline/run/dask.yaml dask worker ...`.
distributed:
  worker:
    profile:
      enabled: false
  admin:
    tick:
      interval: 1s
    system-monitor:
      interval: 5s
