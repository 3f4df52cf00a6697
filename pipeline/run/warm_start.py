"""Imported by the local pool's fork server as it starts: the kernels, loaded once for every worker.

``LocalExecutor`` forks its workers from multiprocessing's fork server, which imports this
module first. Loading numba and the kernels from its cache takes about a second, the larger
part of a short command's fixed cost; here it happens on the other core while the command
builds its study, and every worker begins as a copy of the warm server. Policies and methods
the reactive warm-up does not cover are warmed in each worker at its first such run
(``runner.execute_run``), outside the run's timing.
"""

from pipeline.run.runner import warm_up

try:
    warm_up()
except Exception:  # noqa: BLE001, S110 - a failing kernel fails again in the first run, reported there
    pass
