"""Run a study into its directory, resumably.

Layout of ``runs/<study>/``::

    study.json              the resolved study (every run's problem and parameters), its fingerprint,
                            the code's, and the earlier (smaller) studies it took the directory over from
    runs.parquet            one row per run            } built from the checkpoints, in study
    bodies.parquet          one row per run and body   } order, once every run is finished
    events.parquet          every switch event         }
    timings.parquet         compute time per run: compute_s (wall clock) and cpu_s (the run's
                            CPU time, which does not grow when the machine is busy); not part
                            of the determinism
    states/<run_id>.parquet the logged states of each run
    recordings/<run_id>.rrd the Rerun recording of each run (if recorded)
    .checkpoints/<session>.msgpack  finished runs' rows, a record each (pipeline.run.checkpoints):
                                    a run is finished iff a whole record holds it

Every other file is written under a temporary name and renamed, so an interrupted study
(Ctrl-C or killed) leaves only whole files; running it again keeps the finished runs and
redoes the rest.
"""

from __future__ import annotations

import contextlib
import dataclasses
import itertools
import json
import shutil
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pipeline import io
from pipeline.errors import InputError
from pipeline.model.study import RunSpec, Study
from pipeline.run.checkpoints import Checkpoints
from pipeline.run.executors import Executor, InlineExecutor
from pipeline.run.lock import LOCK_NAME, writer_lock
from pipeline.sinks import rrd_framing, tables
from pipeline.solve import solve

if TYPE_CHECKING:  # pandas is imported where the tables are built: a worker that returns rows never loads it
    import pandas as pd

FORMAT_VERSION = 1


@dataclass(frozen=True)
class Outputs:
    """What a run writes besides its rows (the states table, the recording)."""

    directory: Path
    states: bool = True
    record: bool = False
    # False when workers cannot see ``directory`` (a remote cluster): they write their
    # per-run files to a scratch directory and return the bytes, which the client writes
    shared: bool = True
    live: str | None = None  # gRPC URL of a viewer that every simulated run is also streamed to

    @property
    def states_dir(self) -> Path:
        return self.directory / "states"

    @property
    def recordings_dir(self) -> Path:
        return self.directory / "recordings"

    @property
    def checkpoints_dir(self) -> Path:
        return self.directory / ".checkpoints"


@dataclass
class StudyOutcome:
    study: Study
    directory: Path
    runs: pd.DataFrame
    reused: int
    computed: int
    failed: list[tuple[str, str]] = field(default_factory=list)
    remade: list[str] = field(default_factory=list)  # finished runs simulated again: a per-run file was not whole
    stale_analysis: Path | None = None  # removed: `analyse` had described the tables before these runs
    not_streamed: list[str] = field(default_factory=list)  # runs simulated after the live viewer went away


ANALYSIS_DIR = "analysis"  # where `analyse` writes by default (pipeline.analysis.report), inside the study's directory


def _drop_stale_analysis(d: Path) -> Path | None:
    """Remove the study directory's ``analysis/`` once its tables have changed: --fresh kept the
    discarded study's summary, metrics and figures (6/6 assembled over a table of 0/6), and a
    study that grew kept those of its smaller self. Only a directory ``analyse`` wrote (it has
    its metrics.json) is removed."""
    target = d / ANALYSIS_DIR
    if not (target / "metrics.json").is_file():
        return None
    shutil.rmtree(target)
    return target


WARMED: set[tuple[str, str, str]] = set()  # the (method, policy, variant) this process has warmed up
REACTIVE = (("reactive", "corrected", "corrected"), ("reactive", "corrected", "printed"))


def warm_up(runs: Sequence[RunSpec] = ()) -> None:
    """Compile (or load from numba's cache) the kernels before any run is timed.

    A one-part problem covers the paper's reactive runs. With ``runs``, the first run of each
    method and policy in them is also started, cut short (two switches; a planner run a tenth
    of a second of work): a policy or method can call the kernels with other argument types,
    which numba compiles anew, and on a fresh checkout that took a minute inside the first
    timed run of each worker (the hard benchmark's ``compute_s``, 2026-12-20). Whatever this
    process has warmed already is not warmed again."""
    if not WARMED.issuperset(REACTIVE):
        import numpy as np

        from pipeline.model.params import Params
        from pipeline.model.problem import Problem

        prob = Problem(np.array([0, 20, 0, 20.0]), 1.0, np.array([3.0, 17.0]), np.array([1.0]),
                       np.array([[10.0, 10.0]]), np.array([[12.0, 10.0]]))
        solve(prob, Params(switch_budget=2))
        solve(prob, Params(switch_budget=2, variant="printed"))
        WARMED.update(REACTIVE)
    for spec in warm_up_runs(runs):
        key = (spec.params.method, spec.params.policy, spec.params.variant)
        if key not in WARMED:
            solve(spec.problem, dataclasses.replace(spec.params, switch_budget=2, planner_work_s=0.1))
            WARMED.add(key)


def warm_up_runs(runs: Sequence[RunSpec]) -> list[RunSpec]:
    """The first run of each (method, policy, variant): all ``warm_up`` needs of a study, and
    small enough to send to every Dask worker."""
    first: dict[tuple[str, str, str], RunSpec] = {}
    for spec in runs:
        first.setdefault((spec.params.method, spec.params.policy, spec.params.variant), spec)
    return list(first.values())


LIVE_GONE: set[str] = set()  # live viewers this process found gone: no run is streamed to them again


def _live(url: str | None) -> str | None:
    """``url`` if the live viewer there still listens; else None, for this run and every later one."""
    if url is None or url in LIVE_GONE:
        return None
    from pipeline.sinks.viewers import viewer_answers

    if viewer_answers(url):
        return url
    LIVE_GONE.add(url)
    return None


def execute_run(task: tuple[RunSpec, Outputs]) -> dict[str, Any]:
    """Simulate one run and write its per-run files; return its rows (small, picklable).

    With ``Outputs.shared`` false the files go to a scratch directory and come back as bytes
    under ``"files"`` (relative path -> content), for the client to write.
    """
    spec, out = task
    if (spec.params.method, spec.params.policy, spec.params.variant) not in WARMED:
        warm_up([spec])  # before the clock starts: a worker's first run of a policy
    if not out.shared and (out.states or out.record):  # no files, no scratch (~0.1 ms a run on Dask)
        with tempfile.TemporaryDirectory(prefix="disk-assembly-") as scratch:
            rec = execute_run((spec, dataclasses.replace(out, directory=Path(scratch), shared=True)))
            rec["files"] = {str(p.relative_to(scratch)): p.read_bytes()
                            for p in Path(scratch).rglob("*") if p.is_file()}
            return rec
    t0, c0 = time.perf_counter(), time.thread_time()
    res = solve(spec.problem, spec.params)
    compute_s = time.perf_counter() - t0
    cpu_s = time.thread_time() - c0  # this thread's CPU: what the run cost, however busy the machine
    states = tables.states_frame(spec, res) if out.states else None  # built once, for both files
    if states is not None:
        io.write_parquet(states, out.states_dir / f"{spec.run_id}.parquet")
    live = _live(out.live)
    if out.record or live:
        from pipeline.sinks.recording import write_run_recording

        path = out.recordings_dir / f"{spec.run_id}.rrd" if out.record else None
        write_run_recording(spec, res, path, connect=live, states=states)
    return {
        "run": tables.run_row(spec, res),
        "bodies": tables.bodies_record(spec),
        "events": tables.events_record(spec, res),
        "compute_s": compute_s,
        "cpu_s": cpu_s,
        **({"not_streamed": True} if out.live and live is None else {}),
    }


STUDY_MARKERS = ("study.json", "runs.parquet", ".checkpoints")  # any one: a directory a study wrote


def _effective_runs(resolved: dict[str, Any]) -> dict[str, str]:
    """Each run's id -> everything that decides its rows (its problem, seed, point and effective
    parameters), as canonical JSON: what two studies must agree on to share a finished run."""
    base = resolved["params"]
    return {r["run_id"]: json.dumps({**r, "params": r["params"] or base}, sort_keys=True) for r in resolved["runs"]}


def _why_not_grown(old: dict[str, Any], resolved: dict[str, Any], study: Study) -> str | None:
    """None if ``study`` holds every run of the study ``old`` (a study.json) unchanged, under the
    same code: a larger selection of the same study, more starts, or a sweep with more points.
    Otherwise the first reason why not, for the refusal's message."""
    from pipeline.model.study import code_fingerprint

    if "runs" not in old or old.get("code") != code_fingerprint():
        return "its runs were simulated by other code (the engine, planner or tables changed since)"
    if old.get("name") != study.name:
        return f"it holds the study {old.get('name')!r}, and this is {study.name!r}"
    theirs = _effective_runs(json.loads(json.dumps(resolved)))  # the same JSON types as the file's
    ours = _effective_runs(old)
    ids = "" if "sweep" not in study.spec else (
        "; a sweep's run ids number its grid points (p<k>-...), so a sweep keeps its runs only when new values "
        "come after the old ones, in the first --grid key, with as many digits in k")
    for run_id, blob in ours.items():
        if theirs.get(run_id) == blob:
            continue
        if run_id not in theirs:
            if len(theirs) < len(ours):
                return f"its run {run_id} is not in this study (a study directory grows, it never shrinks)"
            return f"its run {run_id} is not in this study{ids}"
        was, now = json.loads(blob), json.loads(theirs[run_id])
        moved = sorted(k for k in was.keys() | now.keys() if k != "params" and was.get(k) != now.get(k))
        keys = [f"{k} {now.get(k)} (was {was.get(k)})" if k in ("point", "seed") else k for k in moved]
        p_was, p_now = was["params"], now["params"]
        keys += sorted(f"{k}={p_now.get(k)!r} (was {p_was.get(k)!r})"
                       for k in p_was.keys() | p_now.keys() if p_was.get(k) != p_now.get(k))
        why = f"its run {run_id} differs in this study: {', '.join(keys[:3])}"
        return why + (ids if "point" in moved else "")  # a sweep whose points moved
    return None


def prepare_directory(study: Study, out: Outputs, fresh: bool, fp: str | None = None) -> frozenset[str]:
    """Create or check the study directory; refuse to mix results of different studies.

    A directory that holds a smaller study whose every run this one has unchanged (``--goal a``
    then every goal, ``--starts 5`` then 25, a sweep then the same sweep with more points) is
    taken over: its finished runs count as this study's. Returns the fingerprints of the
    earlier studies whose checkpoints are reused so."""
    from pipeline.model.study import code_fingerprint

    d = out.directory
    meta = d / "study.json"
    resolved = study.resolved() if fresh or not meta.exists() else None  # once: for the hash and study.json
    fp = fp or study.fingerprint(resolved)
    # the writer lock is this command's own (taken first, it makes the directory): a new --out is empty
    holds_files = d.is_dir() and any(p.name != LOCK_NAME for p in d.iterdir())
    if fresh and holds_files and not any((d / m).exists() for m in STUDY_MARKERS):
        # --fresh deletes states/ and recordings/ wholesale: never in a directory we did not write
        raise InputError(f"{d}: not a study directory (no study.json, runs.parquet or .checkpoints), so --fresh "
                         "will not empty it; give a new or empty --out")
    if fresh and d.exists():
        for name in ("states", "recordings", ".checkpoints"):
            shutil.rmtree(d / name, ignore_errors=True)
        for f in ("runs.parquet", "bodies.parquet", "events.parquet", "timings.parquet", "study.json"):
            (d / f).unlink(missing_ok=True)
    earlier: frozenset[str] = frozenset()
    rewrite = False
    if meta.exists():
        try:
            old = json.loads(meta.read_text(encoding="utf-8"))
        except ValueError:
            raise InputError(f"{meta}: corrupt; use --fresh to start this study directory anew") from None
        if old.get("fingerprint") != fp:
            resolved = resolved or study.resolved()
            why = _why_not_grown(old, resolved, study)
            if why is not None:
                raise InputError(
                    f"{d}: holds the results of another study, or of another selection of its runs or parameters "
                    f"(fingerprint {old.get('fingerprint')} != {fp}), and this study does not hold all of its runs "
                    f"unchanged: {why}. Use --out DIR for a new directory, or --fresh to delete them all and start anew"
                )
            earlier, rewrite = frozenset([old["fingerprint"], *old.get("includes", [])]), True
        else:  # this study, again: with what it took over then
            earlier = frozenset(old.get("includes", []))
    d.mkdir(parents=True, exist_ok=True)
    for sub in ("", "states", "recordings", ".checkpoints"):  # where a study writes; nothing of the user's
        io.clean_partial_files(d / sub, recursive=False)
    if rewrite or not meta.exists():  # replaced at once (atomically) when this study takes a smaller one over
        # compact: json's C encoder does not indent, and study.json holds every run's problem
        io.write_text(json.dumps({"format": FORMAT_VERSION, "fingerprint": fp, "code": code_fingerprint(),
                                  **({"includes": sorted(earlier)} if earlier else {}),
                                  **(resolved or study.resolved())}, separators=(",", ":")), meta)
    return earlier


def run_study(
    study: Study,
    out: Outputs,
    executor: Executor | None = None,
    *,
    fresh: bool = False,
    on_progress: Callable[[str, dict[str, Any] | None, bool], None] | None = None,
) -> StudyOutcome:
    """Run every unfinished run of ``study`` and (re)build the study's tables.

    ``on_progress(run_id, run_row, reused)`` is called once per run as it finishes. Holds the
    directory's writer lock throughout (:mod:`pipeline.run.lock`): a second writer fails at once.
    """
    _check_unique_ids(study)
    with writer_lock(out.directory):
        return _run_study(study, out, executor or InlineExecutor(), fresh, on_progress)


def _check_unique_ids(study: Study) -> None:
    """Refuse a study that names two runs alike: their states tables and recordings overwrote
    each other, and the tables held two rows under one id, which ``analyse`` then refused. A
    generated study gets them from a value listed twice (``n_parts: [4, 4]``) or from two
    that its labels round alike (densities 0.351 and 0.35 are both ``d0.35``)."""
    seen: set[str] = set()
    for spec in study.runs:
        if spec.run_id in seen:
            raise InputError(f"study {study.name}: two runs are named {spec.run_id} (a value listed twice in the study "
                             "file, or two that round to the same label?); every run needs a name of its own")
        seen.add(spec.run_id)


def _run_study(study: Study, out: Outputs, executor: Executor, fresh: bool,
               on_progress: Callable[[str, dict[str, Any] | None, bool], None] | None) -> StudyOutcome:
    earlier = prepare_directory(study, out, fresh)
    fp = study.fingerprint()
    # only the finished runs' ids are held: their rows are read back from the checkpoints
    # when the tables are built, chunk by chunk, so memory does not grow with the study
    checkpoints = Checkpoints(out.checkpoints_dir, fp, earlier)
    try:
        return _run_with(study, out, executor, checkpoints, on_progress)
    finally:
        checkpoints.close()


def _run_with(study: Study, out: Outputs, executor: Executor, checkpoints: Checkpoints,
              on_progress: Callable[[str, dict[str, Any] | None, bool], None] | None) -> StudyOutcome:
    def kept(run_id: str) -> bool:
        """A run is reused if its rows and the per-run files this study writes are all there and
        whole (a damaged file is written again by running the run again; about 0.1 ms a file)."""
        return ((not out.states or io.parquet_is_whole(out.states_dir / f"{run_id}.parquet"))
                and (not out.record or rrd_framing.is_whole(out.recordings_dir / f"{run_id}.rrd")))

    def damaged(run_id: str) -> bool:
        """A per-run file there but not whole (a missing one is only not made yet: --record added)."""
        states, rec = out.states_dir / f"{run_id}.parquet", out.recordings_dir / f"{run_id}.rrd"
        return ((out.states and states.exists() and not io.parquet_is_whole(states))
                or (out.record and rec.exists() and not rrd_framing.is_whole(rec)))

    ids = {spec.run_id for spec in study.runs}
    finished: set[str] = set()
    remade: list[str] = []
    for rec in checkpoints.scan():  # one record at a time: a big study's rows are never all held
        run_id = rec["run"]["run_id"]
        if run_id in ids and kept(run_id):
            finished.add(run_id)
            if on_progress:
                on_progress(run_id, rec["run"], True)
        elif run_id in ids and damaged(run_id):
            remade.append(run_id)
    todo = _by_instance([spec for spec in study.runs if spec.run_id not in finished])
    reused = len(finished)
    failed: list[tuple[str, str]] = []
    not_streamed: list[str] = []
    with contextlib.closing(executor.run(execute_run, [(s, out) for s in todo])) as results:
        for item in results:
            _record(item, out, checkpoints, failed, finished, on_progress, not_streamed)
    runs = build_tables(study, out, finished, checkpoints)
    computed = len(todo) - len(failed)
    stale = _drop_stale_analysis(out.directory) if computed else None
    return StudyOutcome(study, out.directory, runs, reused, computed, failed, remade, stale, not_streamed)


def _record(item: tuple[Any, Any, BaseException | None], out: Outputs, checkpoints: Checkpoints,
            failed: list[tuple[str, str]], finished: set[str],
            on_progress: Callable[[str, dict[str, Any] | None, bool], None] | None,
            not_streamed: list[str] | None = None) -> None:
    """One finished run: its files written, its record checkpointed (or its failure noted)."""
    (spec, _), rec, exc = item
    if exc is not None:
        failed.append((spec.run_id, f"{type(exc).__name__}: {exc}"))
        if on_progress:
            on_progress(spec.run_id, None, False)
        return
    for rel, content in rec.pop("files", {}).items():
        io.write_bytes(content, out.directory / rel)
    if rec.pop("not_streamed", False) and not_streamed is not None:
        not_streamed.append(spec.run_id)
    checkpoints.append(rec)
    finished.add(spec.run_id)
    if on_progress:
        on_progress(spec.run_id, rec["run"], False)


def _by_instance(specs: list[RunSpec]) -> list[RunSpec]:
    """The runs in study order, those of one instance next to each other: a sweep's grid points
    run each instance again, and side by side they share a task, so a worker computes the
    instance's columns (the feasibility check among them) once, not once a grid point. The
    tables keep study order whatever order the runs finish in."""
    first: dict[tuple, int] = {}
    rank = [first.setdefault(tables.instance_key(s), len(first)) for s in specs]
    return [specs[i] for i in sorted(range(len(specs)), key=rank.__getitem__)]


# The tables are built (and written, a row group each) a chunk of runs at a time, so memory does
# not grow with the study: at most TABLE_CHUNK runs and about EVENT_CHUNK event rows a chunk
# (read back as Python lists, 2000 runs of 300 events each took 500 MB). The paper study and
# every study of a few hundred runs is one chunk.
TABLE_CHUNK = 2000
EVENT_CHUNK = 100_000


def _chunks(order: list[str], checkpoints: Checkpoints) -> list[list[str]]:
    chunks: list[list[str]] = [[]]
    events = 0
    for run_id in order:
        rows = checkpoints.event_rows(run_id)
        if chunks[-1] and (len(chunks[-1]) >= TABLE_CHUNK or events + rows > EVENT_CHUNK):
            chunks.append([])
            events = 0
        chunks[-1].append(run_id)
        events += rows
    return chunks


def _table_chunk(records: list[dict[str, Any]]) -> dict[str, pd.DataFrame]:
    """The four tables' rows of some runs, in bulk: one DataFrame per table, not per run."""
    import pandas as pd

    def concat(key: str) -> pd.DataFrame:
        cols = list(records[0][key]) if records else []
        return pd.DataFrame({c: list(itertools.chain.from_iterable(r[key][c] for r in records)) for c in cols})

    run_ids = [r["run"]["run_id"] for r in records]
    return {
        "runs": pd.DataFrame([r["run"] for r in records]),
        "bodies": concat("bodies"),
        "events": tables.events_table(run_ids, [r["events"] for r in records]),
        "timings": pd.DataFrame({"run_id": run_ids,
                                 "compute_s": [r["compute_s"] for r in records],
                                 "cpu_s": [r["cpu_s"] for r in records]}),
    }


def build_tables(study: Study, out: Outputs, finished: set[str], checkpoints: Checkpoints) -> pd.DataFrame:
    """Combine the finished runs' checkpoints, in study order, into the study's tables.

    Records are read back from the checkpoints (as a resumed run's would be: the same types
    either way, so resumed and uninterrupted studies give the same tables) and written
    a chunk at a time (``_chunks``); the runs table is returned whole (one row a run).
    """
    import pandas as pd

    order = [s.run_id for s in study.runs if s.run_id in finished]
    names = ("runs", "bodies", "events", "timings")
    writers = {name: io.ParquetAppender(out.directory / f"{name}.parquet") for name in names}
    runs: list[pd.DataFrame] = []
    try:
        for chunk in _chunks(order, checkpoints):
            try:
                records = checkpoints.read(chunk)
            except (OSError, KeyError) as exc:
                raise InputError(f"{out.checkpoints_dir}: a checkpoint vanished while the tables were built "
                                 f"({exc}); run the same command again") from None
            frames = _table_chunk(records)
            for name in names:
                writers[name].write(frames[name])
            runs.append(frames["runs"])
        for name in names:
            writers[name].commit()
    except BaseException:
        for w in writers.values():
            w.discard()
        raise
    return pd.concat(runs, ignore_index=True) if len(runs) > 1 else runs[0]
