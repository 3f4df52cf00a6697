"""Parameter sweeps: a study run at every point of a parameter grid, as one study.

A sweep is an ordinary Study whose runs are the base study's runs repeated at each grid
point, with ids ``p<k>-<run_id>`` and a ``point`` label (``k1=8,k3=16``), so the runner,
its resume logic and the tables need nothing new: every run's row carries every parameter,
and analyses group by any of them.

A sweep file looks like::

    study: paper            # built-in name or study file
    grid:                   # parameter -> values; the sweep is their Cartesian product
      k3: [16, 24, 32, 48]
      k1: [8, 32]
    seeds: 10               # optional: starting configurations per goal
    set: {switch_budget: 100}   # optional: fixed overrides for every point
"""

from __future__ import annotations

import itertools
import math
from dataclasses import fields, replace
from pathlib import Path
from typing import Any

from pipeline.errors import InputError
from pipeline.io import read_structured
from pipeline.model.params import Params, parse_override
from pipeline.model.problem import _mapping, check_name
from pipeline.model.study import RunSpec, Study, load_study


def parse_grid_option(text: str) -> tuple[str, list[Any]]:
    """``k3=16,24,32`` -> ("k3", [16.0, 24.0, 32.0]), typed like the parameter."""
    if "=" not in text:
        raise InputError(f"--grid {text!r}: expected KEY=V1,V2,..., e.g. k3=16,24,32")
    key, raw = text.split("=", 1)
    values = [parse_override(f"{key.strip()}={v.strip()}", "--grid")[1] for v in raw.split(",") if v.strip()]
    if not values:
        raise InputError(f"--grid {key}: no values")
    return key.strip(), values


def _label(value: Any) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


def grid_points(grid: dict[str, list[Any]]) -> list[dict[str, Any]]:
    keys = list(grid)
    for k, vals in grid.items():
        if len(set(map(repr, vals))) != len(vals):
            raise InputError(f"--grid {k}: repeated values")
    return [dict(zip(keys, combo)) for combo in itertools.product(*(grid[k] for k in keys))]


MAX_RUNS = 250_000  # a sweep's runs are built and hashed whole, in memory: ~2.5 GB at this size


def sweep_study(
    base: str,
    grid: dict[str, list[Any]],
    seeds: int | None = None,
    overrides: dict[str, Any] | None = None,
    name: str | None = None,
) -> Study:
    """The base study at every grid point (the points in grid order, runs in study order)."""
    if not grid:
        raise InputError("sweep: give at least one --grid KEY=V1,V2,...")
    known = {f.name for f in fields(Params)}
    for k in grid:
        if k not in known:
            raise InputError(f"--grid {k}: unknown parameter (known: {', '.join(sorted(known))})")
    fixed = overrides or {}
    both = sorted(set(fixed) & set(grid))
    if both:
        raise InputError(f"--set {both[0]} and --grid {both[0]}: give it in one of them")
    st = load_study(base, overrides)
    if seeds is not None:
        if seeds < 1:
            raise InputError("--seeds: must be at least 1")
        if "starts" in st.spec:
            spec = {**st.spec, "starts": {**st.spec["starts"], "count": seeds}}
            from pipeline.model.study import study_from_mapping

            st = study_from_mapping(spec, overrides)
        else:
            raise InputError("--seeds: this study has no random starts to draw more of")
    n_points = math.prod(len(v) for v in grid.values())
    if n_points * len(st.runs) > MAX_RUNS:  # before the points are built: a million runs took gigabytes, unsaid
        raise InputError(f"sweep: {n_points:,} points x {len(st.runs):,} runs = {n_points * len(st.runs):,} runs, "
                         f"more than one sweep holds ({MAX_RUNS:,}: its study, built whole, takes about 10 KB a run); "
                         "split the grid into several sweeps (a directory each)")
    runs: list[RunSpec] = []
    points = grid_points(grid)
    for k, vals in grid.items():
        labels = [_label(v) for v in vals]
        if len(set(labels)) != len(labels):
            same = [v for v, lab in zip(vals, labels, strict=True) if labels.count(lab) > 1]
            raise InputError(f"--grid {k}: {same[0]!r} and {same[1]!r} would share the point label "
                             f"{k}={_label(same[0])}; give values that differ in 6 significant digits")
    width = len(str(len(points) - 1))
    seen: dict[tuple[Any, ...], str] = {}
    for index, point in enumerate(points):
        label = ",".join(f"{key}={_label(v)}" for key, v in point.items())
        # runs share their Params object (the study's): validate each point's once, not per run
        at_point: dict[int, Params] = {}
        for r in st.runs:
            params = at_point.get(id(r.params))
            if params is None:
                # --set again after the point: a grid policy's preset must not undo a fixed override
                params = at_point[id(r.params)] = r.params.replace(**point, **fixed)
            runs.append(replace(r, run_id=f"p{index:0{width}d}-{r.run_id}", params=params, point=label))
        signature = tuple(tuple(sorted(q.as_dict().items())) for q in at_point.values())
        if signature in seen:  # e.g. --grid policy=corrected,annealed --set k3_anneal=1: one scheme twice
            raise InputError(f"--grid: the points {seen[signature]} and {label} run with the same parameters "
                             f"(--set {', '.join(sorted(fixed)) or '...'} undoes what tells them apart); "
                             "drop one or the --set")
        seen[signature] = label
    sweep_name = name or f"{st.name}-sweep"
    spec = {"sweep": {"study": st.spec, "grid": grid, "seeds": seeds, "set": overrides or {}}}
    return Study(sweep_name, f"{st.name} over {' x '.join(f'{k}({len(v)})' for k, v in grid.items())}",
                 st.params, tuple(runs), spec)


def load_sweep(path: Path) -> Study:
    """A sweep file (see the module docstring)."""
    data = _mapping(read_structured(path), "sweep", {"study", "grid", "seeds", "set", "name"}, {"study", "grid"})
    grid = data["grid"]
    if not isinstance(grid, dict) or not grid:
        raise InputError("grid: expected a mapping parameter -> list of values")
    typed: dict[str, list[Any]] = {}
    for k, vals in grid.items():
        if not isinstance(vals, list) or not vals:
            raise InputError(f"grid.{k}: expected a non-empty list")
        typed[k] = [_typed(k, v, f"{path.name}: grid") for v in vals]
    fixed = data.get("set") or {}
    if not isinstance(fixed, dict):
        raise InputError("set: expected a mapping parameter -> value")
    overrides = {k: _typed(k, v, f"{path.name}: set") for k, v in fixed.items()}
    seeds = data.get("seeds")
    if seeds is not None and (isinstance(seeds, bool) or not isinstance(seeds, int)):
        raise InputError(f"seeds: expected an integer, got {seeds!r}")
    if seeds is not None and seeds < 1:
        raise InputError(f"{path.name}: seeds: must be at least 1, got {seeds}")
    name = check_name(data["name"], f"{path.name}: name") if "name" in data else path.stem
    return sweep_study(_study_beside(path, data["study"]), typed, seeds, overrides, name)


def _typed(key: str, value: Any, where: str) -> Any:
    """A sweep file's value, as typed: the file's own types count (a quoted "24" is a string, as in
    a study or problem file, where it is refused), then the command line's parsing applies."""
    kinds = {f.name: str(f.type) for f in fields(Params)}  # annotations are strings here (__future__)
    if isinstance(value, str) and kinds.get(key) in ("float", "int", "bool") and _reads_as(value, kinds[key]):
        raise InputError(f"{where}.{key}: expected {'a number' if kinds[key] != 'bool' else 'true or false'}, "
                         f"got the string {value!r} (drop the quotes)")
    return parse_override(f"{key}={value}", where)[1]  # anything else: the command line's message


def _reads_as(text: str, kind: str) -> bool:
    """Whether ``text`` is a value of ``kind`` in quotes (then the quotes are the mistake)."""
    if kind == "bool":
        return text.lower() in ("true", "false", "yes", "no")
    try:
        float(text)
    except ValueError:
        return False
    return True


def _study_beside(path: Path, study: Any) -> str:
    """A sweep file's ``study``: a built-in name, or a study file's path, relative to the sweep
    file's directory (so that the file works from any directory) or else to the current one."""
    from pipeline.model.study import builtin_studies

    text = str(study)
    if text in builtin_studies() or Path(text).is_absolute():
        return text
    beside = path.parent / text
    if beside.is_file():
        return str(beside)
    if not Path(text).is_file():
        raise InputError(f"{path.name}: study {text}: not a built-in study ({', '.join(builtin_studies())}) nor a "
                         f"file beside the sweep file ({beside}) or in the current directory")
    return text
