"""Engine speed: integration steps per second on one core, and the paper study's wall time.

Run: ``python benchmarks/bench_engine.py`` (or ``make bench``). Prints the figures and writes
them to ``benchmarks/engine.md``. Targets (issue 2): >= 2 M steps/s on one core for the
paper's 6-part problem; the 150-run ``paper`` study in < 10 s wall on 2 cores with a warm
compile cache. A cold start (empty numba cache) is reported too.
"""

from __future__ import annotations

import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def steps_per_second(repeats: int = 3) -> dict[str, float]:
    """Single-core throughput of the compiled automaton on the paper study's problems."""
    from pipeline.engine.simulate import simulate
    from pipeline.model.study import load_study
    from pipeline.run.runner import warm_up

    warm_up()
    specs = load_study("paper").runs
    best = None
    for _ in range(repeats):
        steps = evals = 0
        t0 = time.perf_counter()
        for s in specs:
            r = simulate(s.problem, s.params)
            steps += r.steps
            evals += r.evaluations
        dt = time.perf_counter() - t0
        if best is None or dt < best[0]:
            best = (dt, steps, evals)
    dt, steps, evals = best
    return {"runs": len(specs), "steps": steps, "seconds": dt, "steps_per_s": steps / dt,
            "ns_per_step": dt / steps * 1e9, "evals_per_step": evals / steps}


def cli_wall(args: list[str], env: dict[str, str] | None = None, repeats: int = 3) -> float:
    """Best wall time of a fresh `disk-assembly simulate` process (startup included)."""
    best = float("inf")
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as d:
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "pipeline", "simulate", "--out", d, "-q", *args],
                           check=True, env={**os.environ, **(env or {})})
            best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    import numba

    sps = steps_per_second()
    print(f"single core: {sps['steps_per_s'] / 1e6:.2f} M steps/s ({sps['ns_per_step']:.0f} ns/step, "
          f"{sps['evals_per_step']:.2f} potential evaluations/step) over {sps['runs']} runs, "
          f"{sps['steps']} steps in {sps['seconds']:.2f} s")
    bare = ["--no-states", "--no-record"]
    cli_wall(bare, repeats=1)  # make sure the cache is warm
    warm_tables = cli_wall(["--no-record"])
    warm_bare = cli_wall(bare)
    one_job = cli_wall([*bare, "--jobs", "1"], repeats=1)
    with tempfile.TemporaryDirectory() as cache:
        cold = cli_wall(bare, env={"NUMBA_CACHE_DIR": cache}, repeats=1)
    print(f"paper study (150 runs), 2 cores, warm cache: {warm_bare:.2f} s without tables, "
          f"{warm_tables:.2f} s with all tables (no recordings); 1 core: {one_job:.2f} s")
    print(f"cold start (empty numba cache, compile included): {cold:.2f} s")
    ok1 = sps["steps_per_s"] >= 2e6
    ok2 = warm_tables < 10
    lines = [
        "# Engine benchmark",
        "",
        f"`python benchmarks/bench_engine.py` on {platform.machine()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}, numba {numba.__version__}, {time.strftime('%Y-%m-%d')}.",
        "",
        "| figure | value | target |",
        "|---|---|---|",
        f"| integration steps per second, one core | {sps['steps_per_s'] / 1e6:.2f} M "
        f"({sps['ns_per_step']:.0f} ns/step) "
        f"| >= 2 M {'(met)' if ok1 else '(NOT met)'} |",
        f"| potential-gradient evaluations per step | {sps['evals_per_step']:.2f} | |",
        f"| steps in the 150-run study | {sps['steps']:,} | |",
        f"| `paper` study wall time, 2 cores, warm cache, all tables (`--no-record`) | {warm_tables:.2f} s "
        f"| < 10 s {'(met)' if ok2 else '(NOT met)'} |",
        f"| same, no tables at all (`--no-states --no-record`) | {warm_bare:.2f} s | |",
        f"| same, one core (`--jobs 1`) | {one_job:.2f} s | |",
        f"| cold start (empty numba cache: compile + study) | {cold:.2f} s | reported |",
        "",
        "Wall times are whole `disk-assembly simulate` processes (interpreter start, imports and",
        "loading the compiled kernels included), best of 3. Recordings cost extra: see logging.md.",
    ]
    (HERE / "engine.md").write_text("\n".join(lines) + "\n")
    print(f"written {HERE / 'engine.md'}")


if __name__ == "__main__":
    main()
