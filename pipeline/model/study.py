"""Studies: named sets of runs (problem x parameters x seed), each run with a stable id.

A study is either a *generated* study file (built-in ones live in ``pipeline/studies``; the
format is that of ``paper.yaml``: goals from a packing scaled to target log10 beta, starts
drawn at random) or a single problem file. Every run is reproducible from its row in
``runs.parquet``: the study, the goal label and the seed of its starting configuration.
"""

from __future__ import annotations

import functools
import hashlib
import json
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.errors import InputError
from pipeline.io import read_structured
from pipeline.model import paper
from pipeline.model.params import Params
from pipeline.model.problem import (
    Problem,
    _mapping,
    _number,
    _point,
    check_name,
    problem_from_mapping,
    problem_to_mapping,
)

_STUDY_KEYS = {"name", "description", "workspace", "robot", "radii", "goals", "starts", "params"}


def check_tolerances(problem: Problem, params: Params) -> None:
    """The distance tolerances must be small beside the disks: ``goal_tol=1e300`` counted every
    part as placed at step 0, and ``mate_tol=10`` towed a part from 10 units away. Params alone
    can only check that they are positive; the bound needs the problem's radii."""
    smallest, disk = problem.robot_radius, "the robot's"
    if problem.n_parts and float(problem.radii.min()) < smallest:
        i = int(problem.radii.argmin())
        smallest, disk = float(problem.radii[i]), f"part{i}'s"  # named as in the bodies table
    for name, what in (("goal_tol", "a part that far from its goal would count as placed"),
                       ("mate_tol", "the robot would tow a part from that far away")):
        value = getattr(params, name)
        if value >= smallest:
            raise InputError(f"params.{name}: must be smaller than every disk's radius, and {disk} is {smallest:g} "
                             f"in {problem.name}; got {value!r} ({what})")


@dataclass(frozen=True, eq=False)
class RunSpec:
    """Everything one run needs; picklable, so it can go to a worker process."""

    run_id: str
    study: str
    goal: str
    config: int
    seed: int
    problem: Problem
    params: Params
    point: str = ""  # the grid point of a sweep ("k1=8,k3=16"), empty otherwise
    layout: str = ""  # the goal layout: compact or scattered (generated, paper), empty for a problem file

    def __post_init__(self) -> None:
        check_tolerances(self.problem, self.params)

    def __repr__(self) -> str:
        return f"RunSpec({self.study}/{self.run_id})"

    @property
    def log10_beta(self) -> float:
        return self.problem.log10_beta()


@dataclass(frozen=True, eq=False)
class Study:
    name: str
    description: str
    params: Params
    runs: tuple[RunSpec, ...]
    spec: dict[str, Any]

    def __repr__(self) -> str:
        return f"Study({self.name!r}, {len(self.runs)} runs)"

    def fingerprint(self, resolved: dict[str, Any] | None = None) -> str:
        """Hash of everything that determines the results (the study, its parameters and the
        code that computes them): finished runs are reused only under the same fingerprint.
        ``resolved`` is this study's ``resolved()``, if the caller has it (it takes a tenth of a
        second for the paper study over four grid points)."""
        if "_fingerprint" not in self.__dict__:
            blob = json.dumps({"study": self.resolved() if resolved is None else resolved, "code": code_fingerprint()},
                              sort_keys=True).encode()
            self.__dict__["_fingerprint"] = hashlib.sha256(blob).hexdigest()[:16]
        return self.__dict__["_fingerprint"]

    def resolved(self) -> dict[str, Any]:
        """The study as data: its source spec, the parameters and every run's problem.

        Not kept: for a 10 000-run study it is ~90 MB of Python objects.
        """
        return {
            "name": self.name,
            "spec": self.spec,
            "params": self.params.as_dict(),
            "runs": [
                {"run_id": r.run_id, "goal": r.goal, "config": r.config, "seed": r.seed, "point": r.point,
                 "layout": r.layout, "params": r.params.as_dict() if r.params != self.params else None,
                 "problem": problem_to_mapping(r.problem)}
                for r in self.runs
            ],
        }

    def select(self, run_ids: list[str] | None = None, goals: list[str] | None = None,
               max_starts: int | None = None) -> Study:
        """A sub-study (same ids and seeds), e.g. to replay one run."""
        runs = list(self.runs)
        if goals:
            known = sorted({r.goal for r in runs})
            bad = [g for g in goals if g not in known]
            if bad:
                raise InputError(f"--goal {bad[0]}: not a goal of study {self.name} ({', '.join(known)})")
            runs = [r for r in runs if r.goal in goals]
        if max_starts is not None:
            runs = [r for r in runs if r.config < max_starts]
        if run_ids:
            ids = {r.run_id for r in runs}
            bad = [i for i in run_ids if i not in ids]
            if bad:
                raise InputError(f"--run {bad[0]}: no such run in study {self.name}")
            runs = [r for r in runs if r.run_id in run_ids]
        return Study(self.name, self.description, self.params, tuple(runs), self.spec)


# The code a run's results and rows depend on, given its problem and parameters: what computes
# the run (the engine, the planner, the method dispatch, the metrics) and what turns it into rows
# (the tables, the instance measures of generator.py and feasibility.py). Not here, and free to
# change without making finished runs "other code": what builds a study's runs (this module,
# sweep.py, paper.py's starts), whose every output (each run's problem, parameters, seed, layout)
# is in the study's resolved form, and so in its fingerprint; the CLI; the sinks' files, which
# ``log`` rewrites. tests/test_study.py checks that everything these modules import is here too.
RESULT_CODE = ("engine/*.py", "baseline/*.py", "solve.py", "trajectory.py", "model/params.py", "model/policies.py",
               "model/problem.py", "model/feasibility.py", "model/generator.py", "sinks/tables.py")


def result_code_files() -> list[Path]:
    root = Path(__file__).resolve().parents[1]
    return [f for pattern in RESULT_CODE for f in sorted(root.glob(pattern))]


@functools.cache
def code_fingerprint() -> str:
    """Hash of the source of every module that computes results (``RESULT_CODE``)."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for f in result_code_files():
        h.update(str(f.relative_to(root)).encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


def builtin_studies() -> list[str]:
    return sorted(p.name[:-5] for p in resources.files("pipeline.studies").iterdir()
                  if p.name.endswith(".yaml"))


def load_study(name_or_path: str, overrides: dict[str, Any] | None = None) -> Study:
    """A built-in study by name (``paper``) or a study/problem file by path."""
    path = Path(name_or_path)
    if name_or_path in builtin_studies():
        data = read_structured(Path(str(resources.files("pipeline.studies") / f"{name_or_path}.yaml")))
    elif path.suffix.lower() in (".yaml", ".yml", ".json"):
        data = read_structured(path)
    else:
        raise InputError(f"--study {name_or_path}: not a built-in study ({', '.join(builtin_studies())}) "
                         "nor a .yaml/.json file")
    if isinstance(data, dict) and "parts" in data:
        return problem_study(path, overrides)
    return study_from_mapping(data, overrides)


def problem_study(path: Path, overrides: dict[str, Any] | None = None) -> Study:
    """A study of one run: a problem file as it stands."""
    data = read_structured(path)
    problem, file_params = problem_from_mapping(data, default_name=path.stem)
    params = Params.from_mapping({**file_params, **(overrides or {})})
    run = RunSpec(problem.name, problem.name, "goal", 0, 0, problem, params)
    return Study(problem.name, f"problem file {path.name}", params, (run,),
                 {"problem": problem_to_mapping(problem, file_params)})


def _int_list(v: Any, where: str) -> list[int]:
    vals = v if isinstance(v, list) else [v]
    if not vals or any(isinstance(x, bool) or not isinstance(x, int) or x < 1 for x in vals):
        raise InputError(f"{where}: expected a positive integer or a list of them, got {v!r}")
    return vals


def generated_study(data: dict[str, Any], overrides: dict[str, Any] | None = None) -> Study:
    """A study of random problems graded by part count, goal density, workspace fill and goal
    layout (see generator).

    Cell labels (the ``goal`` column) name the dimensions the file sets: ``n08-d0.35`` in a
    legacy file; with a ``fill`` list or a ``layout`` key also the fill and the layout,
    ``n08-d0.35-f0.100-compact`` or ``n08-f0.100-scattered`` (no density: it does not apply).
    Run ids are ``<label>-<instance>``. Seeds of legacy cells are unchanged.
    """
    from pipeline.model.generator import LAYOUTS, generate_problem

    data = _mapping(data, "study", {"name", "description", "robot", "generate", "params"}, {"name", "generate"})
    name = check_name(data["name"])
    gen_keys = {"n_parts", "radius", "density", "instances", "seed", "fill", "margin", "layout"}
    gen = _mapping(data["generate"], "generate", gen_keys, {"n_parts", "instances", "seed"})
    ns = _int_list(gen["n_parts"], "generate.n_parts")
    has_layout = "layout" in gen
    layouts = gen["layout"] if isinstance(gen.get("layout"), list) else [gen.get("layout", "compact")]
    if not layouts or any(lay not in LAYOUTS for lay in layouts):
        raise InputError(f"generate.layout: expected {' or '.join(LAYOUTS)} or a list of them, "
                         f"got {gen.get('layout')!r}")
    if "density" not in gen and "compact" in layouts:
        raise InputError("generate.density: missing (required for compact goals)")
    dens = gen.get("density", [])
    dens = [_number(d, "generate.density") for d in (dens if isinstance(dens, list) else [dens])]
    if "compact" in layouts and not dens:
        raise InputError("generate.density: expected a number or a non-empty list of them")
    (count,) = _int_list(gen["instances"], "generate.instances")
    seed = gen["seed"]
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise InputError(f"generate.seed: expected a non-negative integer, got {seed!r}")
    radius_range = gen.get("radius", [2.5, 5.0])
    radius = (_number(radius_range[0], "generate.radius[0]"), _number(radius_range[1], "generate.radius[1]")) \
        if isinstance(radius_range, list) and len(radius_range) == 2 else None
    if radius is None:
        raise InputError("generate.radius: expected [min, max]")
    fill_list = isinstance(gen.get("fill"), list)
    fills = gen["fill"] if fill_list else [gen.get("fill", 0.044)]
    if not fills:
        raise InputError("generate.fill: expected a number or a non-empty list of them")
    fills = [_number(f, "generate.fill") for f in fills]
    margin = _number(gen.get("margin", 1.0), "generate.margin")
    robot = _mapping(data.get("robot", {"radius": 3.0}), "robot", {"radius"}, {"radius"})
    rho_r = _number(robot["radius"], "robot.radius")
    file_params = data.get("params", {}) or {}
    if not isinstance(file_params, dict):
        raise InputError("params: expected a mapping")
    params = Params.from_mapping({**file_params, **(overrides or {})})
    runs = []
    for n in ns:
        for lay in layouts:
            for fill in fills:
                for d in (dens if lay == "compact" else [None]):
                    parts = [f"n{n:02d}"]
                    if d is not None:
                        parts.append(f"d{d:.2f}")
                    if fill_list or has_layout:
                        parts.append(f"f{fill:.3f}")
                    if has_layout:
                        parts.append(lay)
                    label = "-".join(parts)
                    for i in range(count):
                        # one seed per instance, stable when other cells are added to the grid
                        s = seed + 1000 * n + int(round((d or 0.0) * 100)) * 10_000 + i
                        if fill_list or has_layout:
                            s += int(round(fill * 1000)) * 1_000_000
                        if has_layout:
                            s += (LAYOUTS.index(lay) + 1) * 1_000_000_000
                        try:
                            prob = generate_problem(np.random.default_rng(s), n, radius, d if d else 0.35,
                                                    rho_r, fill, margin, name=f"{name}-{label}",
                                                    layout=lay if has_layout else None)
                        except InputError as exc:
                            raise InputError(f"generate: cell {label} (instance {i}, seed {s}): {exc}") from None
                        runs.append(RunSpec(f"{label}-{i:02d}", name, label, i, s, prob, params, layout=lay))
    return Study(name, str(data.get("description", "")), params, tuple(runs), data)


def study_from_mapping(data: Any, overrides: dict[str, Any] | None = None) -> Study:
    if isinstance(data, dict) and "generate" in data:
        return generated_study(data, overrides)
    data = _mapping(data, "study", _STUDY_KEYS, {"name", "workspace", "robot", "radii", "goals", "starts"})
    name = check_name(data["name"])
    ws = _mapping(data["workspace"], "workspace", {"xmin", "xmax", "ymin", "ymax"},
                  {"xmin", "xmax", "ymin", "ymax"})
    box = np.array([_number(ws[k], f"workspace.{k}") for k in ("xmin", "xmax", "ymin", "ymax")])
    robot = _mapping(data["robot"], "robot", {"radius", "start"}, {"radius", "start"})
    rho_r = _number(robot["radius"], "robot.radius")
    r0 = np.array(_point(robot["start"], "robot.start"))
    if not isinstance(data["radii"], list) or not data["radii"]:
        raise InputError("radii: expected a non-empty list of numbers")
    radii = np.array([_number(v, f"radii[{i}]") for i, v in enumerate(data["radii"])])
    if np.any(radii <= 0):
        raise InputError("radii: every radius must be positive")
    goals = _mapping(data["goals"], "goals", {"packing", "centre", "log10_beta"}, {"log10_beta"})
    targets = goals["log10_beta"]
    if not isinstance(targets, dict) or not targets:
        raise InputError("goals.log10_beta: expected a mapping label -> log10 beta")
    centre = np.array(_point(goals.get("centre", [(box[0] + box[1]) / 2, (box[2] + box[3]) / 2]),
                             "goals.centre"))
    base = paper.base_packing(radii, str(goals.get("packing", "rows")))
    starts = _mapping(data["starts"], "starts", {"count", "seed", "margin"}, {"count", "seed"})
    count, seed = starts["count"], starts["seed"]
    if isinstance(count, bool) or not isinstance(count, int) or count < 1:
        raise InputError(f"starts.count: expected a positive integer, got {count!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise InputError(f"starts.seed: expected a non-negative integer, got {seed!r}")
    margin = _number(starts.get("margin", 1.0), "starts.margin")
    file_params = data.get("params", {}) or {}
    if not isinstance(file_params, dict):
        raise InputError("params: expected a mapping")
    params = Params.from_mapping({**file_params, **(overrides or {})})

    configs = [
        paper.random_configuration(np.random.default_rng(seed + i), radii, box, r0, rho_r, margin)
        for i in range(count)
    ]
    runs = []
    for label, target in targets.items():
        target = _number(target, f"goals.log10_beta.{label}")
        goal = paper.scaled_goal(base, radii, target, centre)
        for i, cfg in enumerate(configs):
            prob = Problem(box, rho_r, r0, radii, cfg, goal, name=f"{name}-{label}")
            runs.append(RunSpec(f"{label}-{i:02d}", name, str(label), i, seed + i, prob, params,
                                layout="compact"))
    return Study(name, str(data.get("description", "")), params, tuple(runs), data)
