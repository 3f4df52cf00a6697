"""Size and write time of the Rerun recordings: every run of a study rebuilt from its tables.

Run: ``python benchmarks/bench_recording.py STUDY_DIR [--repeat 3]``

Builds each run's recording with ``pipeline.sinks.recording.build_recording`` (the one builder
``simulate`` and ``log`` use) in this process, one after the other, into a temporary directory,
timing only the builds (tables are read before the clock starts, after one untimed warm-up
build). Reports the total and mean size per run, the largest recording, and the median over
repeats of the total build time: wall clock, and CPU time of all threads (steadier on a shared
machine). Run it against another checkout's code with ``PYTHONPATH=OTHER_CHECKOUT`` to compare
layouts on the same tables.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from pipeline import io
from pipeline.sinks import logstage, recording


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("study_dir", type=Path)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    tasks = logstage.plan_log(args.study_dir)
    states = {t.run_id: io.read_table(t.states_path) for t in tasks}
    times, cpu, sizes = [], [], []
    with tempfile.TemporaryDirectory() as tmp:  # warm-up, untimed (imports, compiled helpers)
        t = tasks[0]
        recording.build_recording(t.run, t.bodies, states[t.run_id], t.events, Path(tmp) / "warm.rrd")
    for _ in range(args.repeat):
        with tempfile.TemporaryDirectory() as tmp:
            t0, c0 = time.perf_counter(), time.process_time()
            for t in tasks:
                recording.build_recording(t.run, t.bodies, states[t.run_id], t.events, Path(tmp) / f"{t.run_id}.rrd")
            times.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
            sizes = [(Path(tmp) / f"{t.run_id}.rrd").stat().st_size for t in tasks]
    print(f"code: {Path(recording.__file__).resolve().parents[2]}")
    print(f"runs: {len(tasks)}  total: {sum(sizes) / 1e6:.1f} MB  mean: {sum(sizes) / len(sizes) / 1e3:.0f} KB/run  "
          f"max: {max(sizes) / 1e3:.0f} KB")
    print(f"build time (median of {args.repeat}): {statistics.median(times):.2f} s  "
          f"({1e3 * statistics.median(times) / len(tasks):.1f} ms/run)  all: {', '.join(f'{x:.2f}' for x in times)}")
    print(f"CPU time, all threads (median): {statistics.median(cpu):.2f} s  "
          f"({1e3 * statistics.median(cpu) / len(tasks):.1f} ms/run)  all: {', '.join(f'{x:.2f}' for x in cpu)}")


if __name__ == "__main__":
    main()
