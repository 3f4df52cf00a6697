"""Studies at scale (issue 12): overhead a run, Dask against the local pool, a 10 000-run sweep.

Run: ``python benchmarks/bench_scale.py [--skip-big]`` (about 10 minutes on 2
idle cores). Every figure is a whole `disk-assembly` process, as a user runs it:

1. ``disk-assembly --help`` wall time (best of 5).
2. The 600-run sweep (the paper study over k3 = 16, 24, 32, 48, ``--no-states --no-record``)
   on the local pool: wall time, the runs' own compute time (``timings.parquet``: each run's
   ``simulate()`` call) and the efficiency sum(compute_s) / (wall x cores).
3. The same sweep through Dask on clusters started beforehand (a scheduler and two one-thread
   workers on 127.0.0.1), one with the project's Dask settings for short runs
   (``pipeline/run/dask.yaml``) and one with Dask's defaults: wall time and its ratio to the
   local pool's. Five rounds of a local run then a run on each cluster (best of each, and the
   median of the rounds' ratios), a cluster stopped while it is not the one running.
4. A large sweep (the paper study over k1 x k3 x policy, 10 500 runs, states off) on that
   cluster: wall, runs/s, the client's peak memory; killed after about 40 % and resumed (runs
   kept, none run twice); its tables compared with the same sweep on the local pool.
5. The same sweep through a warm daemon started beforehand (``disk-assembly daemon start``), in the
   same rounds: the local pool with the command's start paid once, as the running clusters pay theirs;
   and the tuned cluster's sweep with its client forked from the daemon too.
6. For comparison, the one figure that is not a whole command: the 600-run sweep repeated in one
   Python process whose pool is warm (``bench_warm_session.py``), the efficiency without the
   command's fixed cost.

Writes ``benchmarks/scale.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import psutil

from pipeline.run.checkpoints import checkpointed
from pipeline.run.executors import DASK_SETTINGS

HERE = Path(__file__).resolve().parent
CLI = [sys.executable, "-m", "pipeline"]
SWEEP_600 = ["sweep", "--study", "paper", "--grid", "k3=16,24,32,48", "--no-states", "--no-record", "-q"]
ROUNDS = 5
SWEEP_BIG = ["sweep", "--study", "paper", "--grid", "k1=8,16,32,64,128", "--grid", "k3=16,20,24,32,40,48,64",
             "--grid", "policy=corrected,annealed", "--no-states", "--no-record", "-q"]


def wall(args: list[str], **kw) -> float:
    t0 = time.perf_counter()
    subprocess.run([*CLI, *args], check=True, **kw)
    return time.perf_counter() - t0


def compute_sum(out: Path) -> float:
    import pandas as pd

    return float(pd.read_parquet(out / "timings.parquet")["compute_s"].sum())


def start_cluster(tmp: Path, name: str, settings: bool) -> tuple[str, list[subprocess.Popen]]:
    """A scheduler and two one-thread workers; with ``settings``, all three read the project's Dask
    settings for short runs (``pipeline/run/dask.yaml``, through ``DASK_CONFIG``), as the README
    says to start a cluster; without, Dask's defaults."""
    dask = str(Path(sys.executable).parent / "dask")
    env = {k: v for k, v in os.environ.items() if k != "DASK_CONFIG"}
    if settings:
        env["DASK_CONFIG"] = str(DASK_SETTINGS)
    sched = tmp / f"{name}-scheduler.json"
    procs = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                               "--scheduler-file", str(sched)], env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)]
    while not sched.exists():
        time.sleep(0.1)
    time.sleep(0.2)  # the file is written, then filled
    address = json.loads(sched.read_text())["address"]
    for _ in range(2):
        procs.append(subprocess.Popen([dask, "worker", address, "--host", "127.0.0.1", "--nthreads", "1",
                                       "--no-dashboard"], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
    from distributed import Client

    with Client(address, timeout="30s") as c:
        c.wait_for_workers(2, timeout=60)
    return address, procs


def warm_session() -> dict:
    """The figures of ``bench_warm_session.py`` (its own process, four sweeps)."""
    done = subprocess.run([sys.executable, str(HERE / "bench_warm_session.py"), "--json"], check=True,
                          capture_output=True, text=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def processes(procs: list[subprocess.Popen]) -> list[psutil.Process]:
    """A cluster's processes: the scheduler, the nannies and their worker processes."""
    return [q for p in procs for q in (psutil.Process(p.pid), *psutil.Process(p.pid).children(recursive=True))]


DESCRIBE = {"tuned": "started with `DASK_CONFIG=pipeline/run/dask.yaml`", "default": "Dask's default settings"}


def freeze(procs: list, stop: bool) -> None:
    """Stop (SIGSTOP) or continue (SIGCONT) the cluster's processes."""
    for p in procs:
        p.send_signal(signal.SIGSTOP if stop else signal.SIGCONT)


def peak_rss_mb(args: list[str], kill_after: float | None = None) -> tuple[float, float, int]:
    """(wall s, the process's peak RSS in MB, exit status) of one CLI process."""
    t0 = time.perf_counter()
    log = open(Path(tempfile.gettempdir()) / "bench_scale.stderr", "ab")  # noqa: SIM115 - closed below
    proc = subprocess.Popen([*CLI, *args], stdout=subprocess.DEVNULL, stderr=log)
    if kill_after is not None:
        try:
            proc.wait(timeout=kill_after)
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGKILL)
    _, status, usage = os.wait4(proc.pid, 0)
    log.close()
    return time.perf_counter() - t0, usage.ru_maxrss / 1024, os.waitstatus_to_exitcode(status)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--skip-big", action="store_true", help="only --help and the 600-run sweep")
    a = ap.parse_args()
    cores = len(os.sched_getaffinity(0))
    os.environ["DISK_ASSEMBLY_DAEMON"] = "off"  # a cold command is a cold command; the daemon's runs say so
    lines = ["# Studies at scale", "",
             f"`python benchmarks/bench_scale.py` on {platform.machine()}, {cores} cores, "
             f"{time.strftime('%Y-%m-%d %H:%M')}, load average before: {os.getloadavg()[0]:.2f}.", ""]
    help_s = min(wall(["--help"], stdout=subprocess.DEVNULL) for _ in range(5))
    print(f"--help: {help_s:.3f} s")
    lines += [f"- `disk-assembly --help`: {help_s:.3f} s (best of 5; target <= 0.5 s).", ""]
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        clusters = {"tuned": start_cluster(tmp, "tuned", True), "default": start_cluster(tmp, "default", False)}
        procs = [p for _, ps in clusters.values() for p in ps]
        members = {name: processes(ps) for name, (_, ps) in clusters.items()}
        cluster = [q for m in members.values() for q in m]
        address = clusters["tuned"][0]
        on_dask = ["--executor", "dask", "--scheduler", address]
        daemon = {**os.environ, "DISK_ASSEMBLY_DAEMON": "on", "DISK_ASSEMBLY_DAEMON_DIR": str(tmp / "daemon")}
        try:
            wall(["daemon", "start"], env=daemon, stdout=subprocess.DEVNULL)
            for name, (addr, _) in clusters.items():  # the workers load the kernels
                wall([*SWEEP_600, "--out", str(tmp / f"dwarm-{name}"), "--executor", "dask", "--scheduler", addr])
            freeze(cluster, True)
            wall([*SWEEP_600, "--out", str(tmp / "warm")])  # numba cache warm, files cached
            wall([*SWEEP_600, "--out", str(tmp / "warm-daemon")], env=daemon)
            # rounds of local then Dask (both clusters, in turn first), so that a drift of the machine's
            # speed hits all alike; a cluster is stopped (SIGSTOP) while it is not the one running, so
            # its idle loops take no CPU
            local: list[tuple[float, float]] = []
            warm: list[tuple[float, float]] = []
            dask: dict[str, list[float]] = {name: [] for name in clusters}
            dask_daemon: list[float] = []
            for k in range(ROUNDS):
                out = tmp / f"local{k}"
                w = wall([*SWEEP_600, "--out", str(out)])
                local.append((w, compute_sum(out)))
                out = tmp / f"daemon{k}"
                w = wall([*SWEEP_600, "--out", str(out)], env=daemon)
                warm.append((w, compute_sum(out)))
                for name in (("tuned", "default") if k % 2 == 0 else ("default", "tuned")):
                    freeze(members[name], False)
                    dask[name].append(wall([*SWEEP_600, "--out", str(tmp / f"dask-{name}{k}"), "--executor", "dask",
                                            "--scheduler", clusters[name][0]]))
                    if name == "tuned":  # and its client forked from the daemon, as the local pool's above
                        dask_daemon.append(wall([*SWEEP_600, "--out", str(tmp / f"dask-daemon{k}"), "--executor",
                                                 "dask", "--scheduler", clusters[name][0]], env=daemon))
                    freeze(members[name], True)
            lw, lc = min(local)
            eff = lc / (lw * cores)
            best = {name: min(v) for name, v in dask.items()}
            rounds = {name: [dk / lk for (lk, _), dk in zip(local, v)] for name, v in dask.items()}
            print(f"600-run sweep, local pool: {lw:.2f} s wall, {lc:.2f} s compute, efficiency {eff:.2f}")
            ww, wc = min(warm)
            weff = wc / (ww * cores)
            effs = {"cold": [c / (w * cores) for w, c in local], "daemon": [c / (w * cores) for w, c in warm]}
            print(f"600-run sweep, local pool from the daemon: {ww:.2f} s wall, {wc:.2f} s compute, efficiency "
                  f"{weff:.2f}; median efficiency of the rounds: cold {statistics.median(effs['cold']):.3f}, "
                  f"daemon {statistics.median(effs['daemon']):.3f}")
            for name in clusters:
                print(f"600-run sweep, dask ({name}): {best[name]:.2f} s wall ({best[name] / lw:.2f} x local; median "
                      f"of the rounds {statistics.median(rounds[name]):.2f}; round by round "
                      f"{', '.join(f'{r:.2f}' for r in rounds[name])})")
            warm_rounds = [dk / lk for (lk, _), dk in zip(warm, dask_daemon)]
            print(f"600-run sweep, dask (tuned), client from the daemon: {min(dask_daemon):.2f} s wall; against the "
                  f"local pool from the daemon, median of the rounds {statistics.median(warm_rounds):.2f}")
            one = min(wall(["simulate", "--study", "paper", "--run", "a-00", "--no-states", "--no-record", "-q",
                            "--out", str(tmp / f"one{k}")]) for k in range(3))
            print(f"a one-run study: {one:.2f} s (the fixed cost of a command)")
            one_warm = min(wall(["simulate", "--study", "paper", "--run", "a-00", "--no-states", "--no-record", "-q",
                                 "--out", str(tmp / f"one-daemon{k}")], env=daemon) for k in range(3))
            print(f"a one-run study from the daemon: {one_warm:.2f} s")
            two = min(wall(["simulate", "--study", "paper", "--run", "a-00", "--run", "b-00", "--no-states",
                            "--no-record", "-q", "--out", str(tmp / f"two{k}")]) for k in range(3))
            print(f"a two-run study: {two:.2f} s (the fixed cost of a command on the local pool)")
            k3_16 = "k3=" + ",".join(str(v) for v in range(16, 64, 3))  # 16 values: 2400 runs
            out = tmp / "local2400"
            w2400 = wall([*SWEEP_600[:3], "--grid", k3_16, *SWEEP_600[5:], "--out", str(out)])
            c2400 = compute_sum(out)
            eff2400 = c2400 / (w2400 * cores)
            print(f"2400-run sweep, local pool: {w2400:.2f} s wall, {c2400:.2f} s compute, efficiency {eff2400:.2f}")
            session = warm_session()
            print(f"600-run sweep in a warm Python session: efficiency {session['efficiency']:.2f} "
                  f"(median of {len(session['sweeps']) - 1} sweeps after the first)")
        except BaseException:
            freeze(cluster, False)
            for p in procs[::-1]:
                p.kill()
            raise
        finally:
            subprocess.run([*CLI, "daemon", "stop"], env=daemon, stdout=subprocess.DEVNULL, check=False)
        freeze(cluster, False)
        for p in clusters.pop("default")[1][::-1]:  # the large sweep runs on the tuned cluster alone
            p.kill()
            p.wait()
        try:
            lines += ["## The 600-run sweep (paper x k3 = 16, 24, 32, 48; states and recordings off)", "",
                      f"| executor | wall (best of {ROUNDS}) | sum of compute_s | efficiency | vs local (best) | "
                      "vs local (median of the rounds) |", "|---|---|---|---|---|---|",
                      f"| local pool ({cores} processes) | {lw:.2f} s | {lc:.2f} s | {eff:.2f} | 1.00 | 1.00 |",
                      f"| local pool, each command forked from a running daemon (`disk-assembly daemon start`) | "
                      f"{ww:.2f} s | {wc:.2f} s | {weff:.2f} | {ww / lw:.2f} | "
                      f"{statistics.median(w / lw_ for (w, _), (lw_, _) in zip(warm, local)):.2f} |",
                      *(f"| Dask, running cluster (2 workers x 1 thread), {DESCRIBE[name]} | {best[name]:.2f} s | | | "
                        f"{best[name] / lw:.2f} | {statistics.median(rounds[name]):.2f} |" for name in best),
                      f"| Dask, running cluster, {DESCRIBE['tuned']}, the client forked from the daemon | "
                      f"{min(dask_daemon):.2f} s | | | {min(dask_daemon) / lw:.2f} | "
                      f"{statistics.median(d / lk for d, (lk, _) in zip(dask_daemon, local)):.2f} |", "",
                      f"- {ROUNDS} rounds, each the local pool then both clusters (in turn first; a cluster stopped "
                      "while it is not the one running). Against the local pool round by round: "
                      + "; ".join(f"{name} {', '.join(f'{r:.2f}' for r in rounds[name])}" for name in rounds) + ".",
                      "- Both from the daemon, Dask (tuned) against the local pool round by round: "
                      + ", ".join(f"{r:.2f}" for r in warm_rounds) + f" (median {statistics.median(warm_rounds):.2f}).",
                      "- Where Dask's extra time goes, both executors warm and the runs timed inside them: "
                      "`dask_runs.md` (`bench_dask_runs.py`).",
                      "- Efficiency round by round: cold " + ", ".join(f"{e:.2f}" for e in effs["cold"])
                      + f" (median {statistics.median(effs['cold']):.2f}); from the daemon "
                      + ", ".join(f"{e:.2f}" for e in effs["daemon"]) + f" (median {statistics.median(effs['daemon']):.2f}).",
                      f"- A one-run study from the daemon (best of 3): {one_warm:.2f} s.",
                      f"- The fixed cost of a command (best of 3): {one:.2f} s for a one-run study (`simulate --run "
                      f"a-00`, run in the command's own process), {two:.2f} s for a two-run study (`--run a-00 --run "
                      "b-00`, on the local pool: its fork server and two workers).",
                      f"- Were the pool's fixed cost paid before the runs and nothing else beside them, this sweep's "
                      f"efficiency could reach {lc / (cores * (two + lc / cores)):.2f} at most "
                      "(sum of compute_s / (cores x (fixed cost + sum of compute_s / cores))).",
                      f"- The same sweep over 16 k3 values (2400 runs) on the local pool: {w2400:.2f} s wall, "
                      f"{c2400:.2f} s compute, efficiency {eff2400:.2f}.",
                      f"- The same 600-run sweep {len(session['sweeps'])} times in one Python process through the "
                      "package's API, its pool started once (`benchmarks/bench_warm_session.py`): efficiency "
                      f"{session['efficiency']:.2f} and overhead {session['overhead_s']:.2f} s (median of the sweeps "
                      "after the first, which warms the pool: "
                      + ", ".join(f"{s['compute_s'] / (s['wall_s'] * cores):.2f}" for s in session["sweeps"]) + "). "
                      "What a sweep costs besides its runs once a process is warm; a command pays Python's, numba's "
                      "and the kernels' start on top.", ""]
            if not a.skip_big:
                big = tmp / "big"
                args = [*SWEEP_BIG, "--out", str(big), *on_dask]
                full_w, full_mb, rc = peak_rss_mb([*SWEEP_BIG, "--out", str(tmp / "big-full"), *on_dask])
                assert rc == 0, f"the sweep failed (exit {rc}): see {tempfile.gettempdir()}/bench_scale.stderr"
                import pandas as pd

                n = len(pd.read_parquet(tmp / "big-full" / "runs.parquet"))
                print(f"{n}-run sweep on dask: {full_w:.1f} s, {n / full_w:.1f} runs/s, client peak {full_mb:.0f} MB")
                kw, _, krc = peak_rss_mb(args, kill_after=0.4 * full_w)
                kept = len(checkpointed(big))
                rw, rmb, rrc = peak_rss_mb(args)
                assert rrc == 0 and krc != 0
                runs = pd.read_parquet(big / "runs.parquet")
                lines_after = checkpointed(big)  # one line a computed run, over both sessions
                ok_resume = (len(runs) == n and runs["run_id"].is_unique and len(lines_after) == n
                             and len(set(lines_after)) == n)
                lw_big, lmb, lrc = peak_rss_mb([*SWEEP_BIG, "--out", str(tmp / "big-local")])
                same = all((big / f).read_bytes() == (tmp / "big-local" / f).read_bytes()
                           for f in ("runs.parquet", "bodies.parquet", "events.parquet"))
                print(f"killed after {kw:.1f} s with {kept} runs kept; resumed in {rw:.1f} s; "
                      f"local pool {lw_big:.1f} s; tables equal: {same}")
                lines += [f"## A {n}-run sweep (paper x k1 (5) x k3 (7) x policy (corrected, annealed), states off)", "",
                          "| what | wall | runs/s | client peak RSS |", "|---|---|---|---|",
                          f"| Dask, running cluster, uninterrupted | {full_w:.1f} s | {n / full_w:.1f} | {full_mb:.0f} MB |",
                          f"| local pool | {lw_big:.1f} s | {n / lw_big:.1f} | {lmb:.0f} MB (client, workers apart) |",
                          "",
                          f"- Killed (SIGKILL) after {kw:.1f} s with {kept} finished runs checkpointed; the same command "
                          f"then finished the other {n - kept} in {rw:.1f} s (peak {rmb:.0f} MB). Every run in the "
                          f"tables once, and computed once over both sessions (the checkpoint logs hold {len(lines_after)} "
                          f"lines for {len(set(lines_after))} runs): {ok_resume}.",
                          f"- runs, bodies and events tables of the resumed Dask sweep equal the local pool's bit for "
                          f"bit: {same}.", ""]
        finally:
            for p in procs[::-1]:
                p.kill()
                p.wait()
            shutil.rmtree(tmp, ignore_errors=True)
    if a.skip_big:  # keep the last full run's large-sweep section, saying when it ran
        old = (HERE / "scale.md").read_text() if (HERE / "scale.md").exists() else ""
        if "\n## A " in old and "\n## Before" in old:
            head = old.split("\n", 3)[2]  # the line naming the command, machine and date of that run
            big = old[old.index("\n## A ") + 1:old.index("\n## Before")].rstrip().split("\n")
            if not any(x.startswith("From the last full run") for x in big):
                big[1:1] = ["", f"From the last full run ({head.split(', ', 2)[-1].split(', load')[0]}); "
                            "later runs of this script had `--skip-big`."]
            lines += [*big, ""]
    lines += ["## Before", "",
              "- Issue 12's own figures: efficiency 0.46 on the 600-run sweep, Dask 1.48x the local pool.",
              "- This script at 163fc65 (2026-12-15 06:00, a JSON file per checkpoint, a task a run in the local pool, "
              "a queue message a run): efficiency 0.63 (8.98 s wall, 11.35 s of runs), Dask 1.21x; the 10 500-run "
              "sweep at 42.2 runs/s with a client peak of 914 MB (with a CI run sharing the cores).",
              "- Efficiency falls when runs get faster: the fixed cost of a command stays, and on this VM a run's "
              "speed depends on what the other core does (12.4 ms a run here, 19 ms at 06:00).",
              "- 2026-12-17, numba started without its BLAS probe (`pipeline.engine.kernels.start_numba`): the warm-up "
              "every command and worker pays (`pipeline.run.runner.warm_up`) took 1.12-1.62 s before and 0.84-1.26 s "
              "after (four alternating pairs of processes, a checkout of 1dea761's parent against it).",
              "- 2026-12-15 08:53, the full run before this one: "
              "`--help` 0.158 s, the 600-run sweep 4.86 s on the local pool (efficiency 0.69) and 5.95 s on "
              "Dask (1.23x), a one-run study 0.93 s, the 2400-run sweep's efficiency 0.81. On 2026-12-17 11:04 the VM "
              "ran everything about 3-4x slower (`python -c pass` 0.03 s, `--help` 0.46-0.53 s by hand right after).",
              "- 2026-12-17 11:04 (`--skip-big`, that slow VM): `--help` 0.659 s, the 600-run sweep 18.95 s on the local "
              "pool (efficiency 0.61) and 19.85 s on Dask (1.05x), a one-run study 3.81 s, the 2400-run sweep's "
              "efficiency 0.77.",
              "- 2026-12-18 17:05 (`--skip-big`; the local runs then the Dask runs, not yet in rounds): efficiency 0.65, "
              "Dask 1.16x.",
              "- 2026-12-18 19:56-20:05, in rounds: the code before the two Dask changes below, Dask 1.15x (rounds 1.18, "
              "1.13, 1.15); with a worker no longer making a scratch directory for a run that writes no file (it cost "
              "0.2 ms a run, 2.5 % of a worker's samples under py-spy), 1.12x (1.06, 1.14, 1.13); with a batch also "
              "sending its outcomes every 0.5 s instead of 0.25 s (half the messages through the scheduler), 1.11x "
              "(1.07, 1.07, 1.12) and 1.07x (1.07, 1.08, 1.07).",
              "- 2026-12-18 20:02 (`--skip-big`, in rounds, the run this file showed until 2026-12-20): `--help` 0.198 "
              "s, the 600-run sweep 5.47 s on the local pool (efficiency 0.66) and 6.12 s on Dask (1.12x; rounds 1.13, "
              "1.12, 1.09), a one-run study 1.16 s, the 2400-run sweep's efficiency 0.79. On 2026-12-20 the same VM ran "
              "a one-run study in 1.8-2.4 s with that code and with the new one alike (three alternating pairs), so the "
              "figures above are a slower VM, not slower code.",
              "- 2026-12-20 14:47 (`--skip-big`, in rounds; before Dask workers warmed up ahead of their first task, "
              "463de4e): `--help` 0.334 s, the 600-run sweep 7.71 s on the local pool (efficiency 0.62) and 9.42 s on "
              "Dask (1.22x; rounds 1.15, 1.07, 1.31), a one-run study 2.02 s, the 2400-run sweep's efficiency 0.75.",
              "- 2026-12-20 17:06 (`--skip-big`, in rounds, the code of the run above): `--help` 0.317 s, the 600-run "
              "sweep 8.73 s on the local pool (efficiency 0.64) and 9.08 s on Dask (1.04x; rounds 1.04, 1.04, 1.09), a "
              "one-run study 2.26 s. Four minutes later the run above gave 1.14x: one round's ratio moves by more than "
              "any of today's changes.",
              "- 2026-12-20 17:08 (`--skip-big`, in rounds; before the fork server, d8310a4): `--help` 0.394 s, the "
              "600-run sweep 6.85 s on the local pool (efficiency 0.64) and 7.77 s on Dask (1.14x; rounds 1.35, 1.15, "
              "1.10), a one-run study 1.42 s, the 2400-run sweep's efficiency 0.76.",
              "- 2026-12-20 22:33 (`--skip-big`, in rounds; the fork server, before a one-run study went to it, "
              "268b5bd): `--help` 0.242 s, the 600-run sweep 6.30 s on the local pool (efficiency 0.65) and 7.27 s on "
              "Dask (1.15x; rounds 1.08, 1.27, 1.13), a one-run study 1.61 s, a two-run study 1.30 s, the 2400-run "
              "sweep's efficiency 0.79.",
              "- 2026-12-21 10:36 (`--skip-big`, in rounds, the code of the 10:55 run below, twenty minutes before "
              "it): `--help` 0.262 s, the 600-run sweep 5.48 s on the local pool (efficiency 0.67) and 6.46 s on Dask "
              "(1.18x; rounds 1.27, 1.18, 1.24), a one-run study 1.17 s, a two-run study 1.33 s, the 2400-run sweep's "
              "efficiency 0.80.",
              "- 2026-12-21 10:55, the full run before the Dask settings for short runs (one cluster, Dask's defaults, "
              "three rounds): `--help` 0.183 s, the 600-run sweep 4.93 s on the local pool (efficiency 0.69) and "
              "5.80 s on Dask (1.18x; rounds 1.18, 1.14, 1.20), a one-run study 0.87 s, a two-run study 0.91 s, the "
              "2400-run sweep's efficiency 0.81; the 10 500-run sweep 97.5 s on Dask (107.7 runs/s, client peak 332 "
              "MB) and 79.8 s on the local pool, killed after 39.0 s and resumed in 61.8 s, tables equal.",
              "- 2026-12-21 11:38-11:52, scratch scripts (a cluster with Dask's defaults beside one with the settings "
              "of `pipeline/run/dask.yaml` plus a 2 s memory monitor, in alternating rounds with the local pool): "
              "median ratios to the local pool 1.21 against 1.16 (5 rounds), 1.19 against 1.11 (8 rounds), 1.24 "
              "against 1.07 (4 rounds; over one sweep the nannies used 0.16-0.20 s of CPU each with the defaults and "
              "0.00-0.01 s with the settings, the scheduler 0.57-0.69 s against 0.39-0.53 s), and with four clusters "
              "at once 1.23 against 1.18 (8 rounds; the profiler alone off 1.21, the event-loop probe alone slowed "
              "1.20).",
              "- 2026-12-21 11:54 (`--skip-big`, this script with both clusters): `--help` 0.212 s, the 600-run sweep "
              "5.03 s on the local pool (efficiency 0.70); Dask with the settings 1.12x (median of the rounds 1.10; "
              "rounds 1.00, 1.11, 1.12, 1.10, 1.01), with the defaults 1.15x (median 1.18; rounds 1.08, 1.30, 1.20, "
              "1.18, 0.93); a one-run study 0.85 s, a two-run study 1.08 s, the 2400-run sweep's efficiency 0.80.",
              "- 2026-12-21 12:00-12:10, a batch's queue puts made by a thread of its own while the runs go on "
              "(py-spy had shown a worker's task thread waiting on them, on the queue's creation and on the done "
              "variable in about 6 % of its samples), against the code before, both clusters with the settings, in "
              "alternating rounds: median ratios 1.08 against 1.06 (8 rounds) and 1.15 against 1.14 (14 rounds). "
              "No gain: on 2 shared cores the scheduler needs the core a waiting worker leaves anyway. Not kept.",
              "- 2026-12-21 12:58, the events' categorical columns built from their codes (`runner._table_chunk`; "
              "the tables are byte for byte the same), after the 12:11 full run: `python benchmarks/ab_overhead.py "
              "7b0f176 --pairs 5` gave a median efficiency of 0.653 before and 0.675 after, and a median overhead of "
              "2.61 s before and 2.33 s after, lower in every pair (a slow hour: 7 s sweeps).",
              "- 2026-12-21 12:11, the full run before the tables' faster categorical columns (1074637): `--help` "
              "0.198 s, the 600-run sweep 6.19 s on the local pool (efficiency 0.68); Dask with the settings 1.03x "
              "(median of the rounds 1.13; rounds 1.21, 1.06, 1.14, 1.02, 1.13), with the defaults 1.11x (median "
              "1.13; rounds 1.17, 1.10, 1.11, 1.15, 1.13); a one-run study 1.30 s, a two-run study 1.41 s, the "
              "2400-run sweep's efficiency 0.81; its 10 500-run sweep at 94.8 runs/s on Dask (108.1 on the local "
              "pool), a client peak of 333 MB; killed after 44.3 s with 5263 runs kept, the rest in 53.4 s.",
              "- 2026-12-21 13:17 (`--skip-big`, the code of 1074637, before the events went into checkpoints as "
              "bytes): `--help` 0.262 s, the 600-run sweep 5.78 s on the local pool (efficiency 0.69); Dask with the "
              "settings 1.17x (median 1.17; rounds 1.16, 1.17, 1.26, 1.24, 1.14), with the defaults 1.27x (median "
              "1.20); a one-run study 1.25 s, a two-run study 1.29 s, the 2400-run sweep's efficiency 0.80.",
              "- 2026-12-21 14:05, a run's events checkpointed as the engine's float64 array in bytes instead of a "
              "list of numbers or names a column (`tables.events_record`; the tables byte for byte the same): "
              "`python benchmarks/ab_overhead.py b7ad564 --pairs 6` gave a median efficiency of 0.676 before and "
              "0.721 after, the median overhead (wall - sum of compute_s / cores) 2.06 s and 1.82 s, lower in every "
              "pair (by 0.20-0.68 s). The tables after the last run took 0.13-0.15 s instead of 0.29-0.46 s "
              "(timestamps in a traced sweep); a run's record crosses from the worker as a few byte strings.",
              "- 2026-12-21 14:16, the full run after that change and before the Dask client's import of the table "
              "libraries moved after its first tasks (adbf408): `--help` 0.172 s, the 600-run sweep 4.19 s on the "
              "local pool (efficiency 0.73); Dask with the settings 1.11x (median 1.11; rounds 1.13, 1.07, 1.09, "
              "1.11, 1.11), with the defaults 1.14x (median 1.12); a one-run study 0.79 s, the 2400-run sweep's "
              "efficiency 0.86, a warm session's 0.90; the 10 500-run sweep at 151.2 runs/s on Dask (160.6 on the "
              "local pool), a client peak of 274 MB.",
              "- 2026-12-21 14:25-14:29, that move: 8 alternating pairs of Dask sweeps on one running cluster with "
              "the settings, a client of 173399e against one of the change (a scratch copy of what is now "
              "`benchmarks/ab_dask.py`): median 4.80 s against 4.60 s, faster in 7 of 8 pairs; at 15:05 "
              "`python benchmarks/ab_dask.py 173399e --pairs 3` gave 4.98 s against 4.93 s, faster in 3 of 3 "
              "(by 0.29, 0.05, 0.25 s). The local pool's import was already beside the fork server's start and did not "
              "move (`ab_overhead.py HEAD --pairs 4`: median efficiency 0.734 and 0.737).",
              "- 2026-12-21 14:45 (`--skip-big`, the code of the full run above, seven minutes after it; the VM's "
              "fastest hour that day, `--help` 0.149 s): the 600-run sweep 3.70 s on the local pool (efficiency "
              "0.77); Dask with the settings 1.11x (median 1.08; rounds 1.08, 1.12, 1.09, 1.07, 1.07), with the "
              "defaults 1.11x (median 1.07; rounds 1.07, 1.13, 1.09, 1.07, 1.06); a one-run study 0.69 s, the "
              "2400-run sweep's efficiency 0.87, a warm session's 0.90.",
              "- 2026-12-21 18:05, tried and not kept: the local pool's call of `load_table_libraries` (pandas, "
              "pyarrow) moved from before its first batches to after them, since a traced sweep reached "
              "`LocalExecutor.run` 1.1-1.3 s after its start with the import on the way: `python "
              "benchmarks/ab_overhead.py d2f9441 --pairs 6` gave a median efficiency of 0.697 before and 0.672 "
              "after (overhead 1.74 s and 2.05 s, worse in all six pairs; a slow hour, 12-15 ms a run). The import "
              "beside the fork server's start costs the runs nothing; after it, it takes a core from the workers.",
              "- 2026-12-21 19:00, numba's cffi support left out at start (`start_numba`; cffi's C parser was 20-25"
              " ms of a kernel load in `-X importtime`): `python benchmarks/ab_overhead.py 66d4b41 --pairs 6` gave "
              "a median overhead of 2.12 s before and after (efficiency 0.711 and 0.723), within this VM's noise in"
              " a slow hour (15-20 ms a run). Kept: it cannot cost anything, and a Dask worker's start is shorter "
              "by as much.",
              "- 2026-12-21 14:37, the full run this file showed until 20:21, before the warm daemon: `--help` "
              "0.168 s, the 600-run sweep 4.16 s on the local pool (efficiency 0.75); Dask with the settings 1.09x "
              "(median 1.09), with the defaults 1.12x (median 1.12); a one-run study 0.84 s, a two-run study 0.90 "
              "s, the 2400-run sweep's efficiency 0.85, a warm session's 0.89.",
              "- 2026-12-21 20:21 (`--skip-big`, the first run with the warm daemon, 3bdc562; `--help` 0.365 s): "
              "the 600-run sweep 5.70 s on the local pool (efficiency 0.70, median of the rounds 0.72) and 4.70 s "
              "from the daemon (0.85, median 0.85, rounds 0.84-0.88); Dask with the settings 1.19x (median 1.21), "
              "with the defaults 1.22x (median 1.24); a one-run study 1.30 s cold and 0.29 s from the daemon, the "
              "2400-run sweep's efficiency 0.86, a warm session's 0.88.",
              "- 2026-12-21 21:01 (`--skip-big`, the daemon's code after its review, 793e6d0; a review helper "
              "sharing the cores, runs about 20 ms): `--help` 0.224 s, the 600-run sweep 8.47 s on the local pool "
              "(efficiency 0.74, median of the rounds 0.74) and 7.76 s from the daemon (0.85, median 0.86, rounds "
              "0.83-0.86); Dask with the settings 1.11x (median 1.09), with the defaults 1.47x (median 1.28); a "
              "one-run study 1.72 s cold and 0.36 s from the daemon, the 2400-run sweep's efficiency 0.86, a warm "
              "session's 0.88.",
              ""]
    (HERE / "scale.md").write_text("\n".join(lines) + "\n")
    print(f"written {HERE / 'scale.md'}")


if __name__ == "__main__":
    main()
