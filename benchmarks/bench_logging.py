"""The cost of logging: the paper study with and without its tables and recordings.

Run: ``python benchmarks/bench_logging.py [--repeat 3] [--study paper] [--jobs N]``

Times ``disk-assembly simulate --study paper`` into fresh temporary directories, as a user
would run it (process start, imports, worker pool included), in three configurations:

- ``off``: ``--no-states --no-record`` (only runs/bodies/events tables),
- ``states``: ``--no-record`` (plus the per-step states tables),
- ``on``: the default, tables and Rerun recordings.

The numba cache is warmed by one untimed run first. Configurations alternate within each
repeat and the median wall time is reported, since the machine may be shared. The issue's
budget: ``on`` at most 3x ``off``. Writes the figures to benchmarks/logging.md.
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
CONFIGS = {"off": ["--no-states", "--no-record"], "states": ["--no-record"], "on": []}
BUDGET = 3.0


def cli() -> list[str]:
    exe = Path(sys.executable).with_name("disk-assembly")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "pipeline"]


def run(study: str, extra: list[str], out: Path, jobs: int | None) -> float:
    shutil.rmtree(out, ignore_errors=True)
    cmd = [*cli(), "simulate", "--study", study, "--out", str(out), "--quiet", *extra]
    if jobs:
        cmd += ["--jobs", str(jobs)]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True)
    return time.perf_counter() - t0


def du(path: Path) -> int:
    if not path.exists():
        return 0
    if path.is_file():
        return path.stat().st_size
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def mb(n: int) -> str:
    return f"{n / 1e6:.1f} MB"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--study", default="paper")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--jobs", type=int, default=None)
    ap.add_argument("--no-write", action="store_true", help="do not write benchmarks/logging.md")
    args = ap.parse_args()

    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="bench-logging-") as tmp:
        root = Path(tmp)
        run(args.study, [], root / "warm", args.jobs)  # numba cache, page cache, rerun import
        times: dict[str, list[float]] = {k: [] for k in CONFIGS}
        for _ in range(args.repeat):
            for name, extra in CONFIGS.items():
                times[name].append(run(args.study, extra, root / name, args.jobs))
        on = root / "on"
        sizes = {
            "states/": du(on / "states"),
            "recordings/": du(on / "recordings"),
            "runs, bodies, events, timings, study.json": sum(
                du(on / f) for f in ("runs.parquet", "bodies.parquet", "events.parquet", "timings.parquet",
                                     "study.json")),
            "total": du(on),
        }
        n_rec = len(list((on / "recordings").glob("*.rrd")))
        rows = sum(1 for _ in (on / "states").glob("*.parquet"))

    med = {k: statistics.median(v) for k, v in times.items()}
    ratio = med["on"] / med["off"]
    lines = [
        f"# Cost of logging: `{args.study}` study",
        "",
        f"Measured by `python benchmarks/bench_logging.py` ({args.repeat} repeats, median wall time of the whole "
        f"`disk-assembly simulate` command; {os.cpu_count()} cores, Python {platform.python_version()}, "
        f"load average {load0:.1f} before / {os.getloadavg()[0]:.1f} after: other work on the machine slows "
        "both configurations).",
        "",
        "| configuration | flags | wall time (median) | all repeats |",
        "|---|---|---|---|",
    ]
    for name, extra in CONFIGS.items():
        flags = " ".join(extra) or "(default)"
        lines.append(f"| {name} | `{flags}` | {med[name]:.2f} s | "
                     + ", ".join(f"{t:.2f}" for t in times[name]) + " |")
    lines += [
        "",
        f"**Ratio on / off: {ratio:.2f}x** (budget {BUDGET:.0f}x: {'met' if ratio <= BUDGET else 'NOT met'}); "
        f"states only / off: {med['states'] / med['off']:.2f}x.",
        "",
        f"Disk size of the outputs ({n_rec} recordings, {rows} states tables):",
        "",
        "| output | size |",
        "|---|---|",
        *[f"| {k} | {mb(v)} |" for k, v in sizes.items()],
        "",
    ]
    text = "\n".join(lines)
    print(text)
    if not args.no_write:  # this section only: the sections after it were measured by other scripts
        old = (HERE / "logging.md").read_text(encoding="utf-8") if (HERE / "logging.md").exists() else ""
        rest = old[old.index("\n## "):] if "\n## " in old else ""
        (HERE / "logging.md").write_text(text.rstrip("\n") + "\n" + rest, encoding="utf-8")
    if ratio > BUDGET:
        sys.exit(f"logging costs {ratio:.2f}x (> {BUDGET}x)")


if __name__ == "__main__":
    main()
