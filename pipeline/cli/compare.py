"""``compare``: several runs side by side in one recording (see pipeline.sinks.compare)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from pipeline.cli.common import QuietOpt, err, user_errors
from pipeline.errors import InputError


@user_errors
def compare(
    targets: Annotated[list[Path], typer.Argument(
        help="Runs as STUDY_DIR/RUN_ID (or RUN.rrd), or one study or sweep directory with --run and --by.")],
    out: Annotated[Path, typer.Option("--out", "-o", metavar="FILE.rrd", help="The comparison recording to write.")],
    run_id: Annotated[str | None, typer.Option(
        "--run", help="With a study or sweep directory: the instance, GOAL-START (e.g. a-07).")] = None,
    by: Annotated[str | None, typer.Option(
        "--by", help="With --run: one run per value of this runs.parquet column, e.g. policy.")] = None,
    align: Annotated[str, typer.Option(
        "--align", help="The shared timeline: step, sim_time, or progress (the fraction of each run done).")] = "step",
    quiet: QuietOpt = False,
) -> None:
    """Write one recording holding several runs side by side, to open with `rerun FILE.rrd`.

    [bold]disk-assembly compare runs/paper/a-07 runs/try/a-07 --out a-07.rrd[/bold], or every
    policy's run of one instance of a sweep: [bold]disk-assembly compare runs/paper-sweep --run a-07
    --by policy --out a-07.rrd[/bold]. Each run sits under its own entity root (its label), with a
    workspace view per run, the potentials and clearances overlaid in one plot each, and every run's
    mode lanes and events. Stale recordings (not matching their study's tables) are refused.
    """
    from pipeline.sinks import compare as cmp
    from pipeline.sinks import viewers

    if out.suffix != ".rrd":
        raise InputError(f"--out {out}: expected a .rrd file name")
    if align not in cmp.ALIGN:
        raise InputError(f"--align {align}: expected one of {', '.join(cmp.ALIGN)}")
    members: list[cmp.Member] = []
    if by is not None or (run_id is not None and len(targets) == 1 and targets[0].is_dir()):
        if len(targets) != 1 or not targets[0].is_dir() or run_id is None or by is None:
            raise InputError("--by: give one study or sweep directory, --run GOAL-START and --by COLUMN")
        study_dir: Path = targets[0]
        for label, rid in cmp.members_by(study_dir, run_id, by):
            path = viewers.resolve_recording(study_dir, rid)
            members.append(cmp.Member(label, path, cmp.runs_row(study_dir, rid)))
        if len(members) < 2:
            raise InputError(f"--by {by}: run {run_id} has only one value of {by} in {study_dir}")
    else:
        if run_id is not None:
            raise InputError("--run: only with one study or sweep directory (and --by)")
        found: list[tuple[Path, Path | None]] = []
        for target in targets:
            path = viewers.resolve_recording(target)
            home = path.parent.parent
            found.append((path, home if path.parent.name == "recordings" and (home / "runs.parquet").exists() else None))
        one_study = len({d for _, d in found}) == 1
        for path, home_dir in found:
            row = cmp.runs_row(home_dir, path.stem) if home_dir else {"run_id": path.stem}
            label = path.stem if one_study or home_dir is None else f"{home_dir.name}/{path.stem}"
            members.append(cmp.Member(label, path, row))
    where = out.resolve()
    if where in {m.path.resolve() for m in members} or (
            where.parent.name == "recordings" and (where.parent.parent / "runs.parquet").exists()):
        raise InputError(f"--out {out}: inside a study's recordings/ (a run's recording would be replaced or "
                         "listed as one of its runs); write the comparison elsewhere")
    roots = cmp.build_compare(members, out, align)
    if not quiet:
        err.print(f"wrote {out}: {', '.join('/' + r for r in roots)} (open it with `rerun {out}`)", highlight=False)
