"""The assembly problem: workspace, robot, parts, goals. Validated once, whatever its source.

A problem file (YAML or JSON) looks like::

    name: two-parts            # optional
    workspace: {xmin: 0, xmax: 80, ymin: 0, ymax: 80}
    robot: {radius: 3, start: [4, 76]}
    parts:
      - {radius: 2.5, start: [20, 20], goal: [40, 40]}
      - {radius: 3.0, start: [60, 20], goal: [47, 40]}
    params: {k3: 24}           # optional controller parameters (see Params)

Validation errors name the field (``parts[1].goal``) and the reason, as an InputError.
A goal that is valid but unreachable is not an input error: the run ends at a fixed point.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.errors import InputError
from pipeline.io import read_structured
from pipeline.model.params import Params

_TOP_KEYS = {"name", "workspace", "robot", "parts", "params"}


@dataclass(frozen=True, eq=False)
class Problem:
    """One instance: N disk parts to be moved from ``starts`` to ``goals`` by a disk robot.

    Attributes:
        box: workspace (xmin, xmax, ymin, ymax).
        robot_radius: rho_r.
        robot_start: r(0), shape (2,).
        radii: rho_i, shape (N,).
        starts: b(0), shape (N, 2).
        goals: d, shape (N, 2).
        name: a label for tables and messages.

    """

    box: np.ndarray
    robot_radius: float
    robot_start: np.ndarray
    radii: np.ndarray
    starts: np.ndarray
    goals: np.ndarray
    name: str = "problem"

    @property
    def n_parts(self) -> int:
        return int(self.radii.shape[0])

    def __post_init__(self) -> None:
        for attr in ("box", "robot_start", "radii", "starts", "goals"):
            arr = np.array(getattr(self, attr), dtype=np.float64)
            arr.setflags(write=False)
            object.__setattr__(self, attr, arr)
        object.__setattr__(self, "robot_radius", float(self.robot_radius))
        validate(self)

    def log10_beta(self) -> float:
        """log10 of the destination beta (ordered pairs, as printed): the paper's difficulty."""
        return log10_beta(self.goals, self.radii)

    def with_starts(self, starts: np.ndarray, name: str | None = None) -> Problem:
        return Problem(self.box, self.robot_radius, self.robot_start, self.radii, starts,
                       self.goals, name or self.name)


def log10_beta(positions: np.ndarray, radii: np.ndarray) -> float:
    """Sum over ordered pairs i != j of log10(|b_i - b_j|^2 - rho_ij^2); -inf if any overlap."""
    diff = positions[:, None, :] - positions[None, :, :]
    c = (diff**2).sum(-1) - (radii[:, None] + radii[None, :]) ** 2
    off = ~np.eye(len(radii), dtype=bool)
    if np.any(c[off] <= 0):
        return -math.inf
    return float(np.log10(c[off]).sum())


def _overlaps(pos: np.ndarray, radii: np.ndarray) -> tuple[int, int] | None:
    n = len(radii)
    for i in range(n):
        for j in range(i + 1, n):
            if np.hypot(*(pos[i] - pos[j])) <= radii[i] + radii[j]:
                return i, j
    return None


def validate(p: Problem) -> None:
    """Check shapes, finiteness, positivity, containment and non-overlap; raise InputError."""
    n = p.radii.shape[0] if p.radii.ndim == 1 else -1
    if p.radii.ndim != 1 or n == 0:
        raise InputError("parts: need at least one part")
    if p.box.shape != (4,):
        raise InputError("workspace: expected xmin, xmax, ymin, ymax")
    for name, arr, shape in (
        ("workspace", p.box, (4,)),
        ("robot.start", p.robot_start, (2,)),
        ("parts.start", p.starts, (n, 2)),
        ("parts.goal", p.goals, (n, 2)),
    ):
        if arr.shape != shape:
            raise InputError(f"{name}: expected shape {shape}, got {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise InputError(f"{name}: coordinates must be finite")
    xmin, xmax, ymin, ymax = p.box
    if not (xmax > xmin and ymax > ymin):
        raise InputError("workspace: need xmax > xmin and ymax > ymin")
    if not (math.isfinite(p.robot_radius) and p.robot_radius > 0):
        raise InputError(f"robot.radius: must be a positive finite number, got {p.robot_radius}")
    for i, rad in enumerate(p.radii):
        if not (math.isfinite(rad) and rad > 0):
            raise InputError(f"parts[{i}].radius: must be a positive finite number, got {rad}")

    def inside(label: str, xy: np.ndarray, rad: float) -> None:
        if not (xmin + rad < xy[0] < xmax - rad and ymin + rad < xy[1] < ymax - rad):
            raise InputError(f"{label}: body of radius {rad:g} at ({xy[0]:g}, {xy[1]:g}) "
                             "is not inside the workspace")

    inside("robot.start", p.robot_start, p.robot_radius)
    for i in range(n):
        inside(f"parts[{i}].start", p.starts[i], p.radii[i])
        inside(f"parts[{i}].goal", p.goals[i], p.radii[i])
    hit = _overlaps(p.starts, p.radii)
    if hit:
        raise InputError(f"parts[{hit[1]}].start: overlaps parts[{hit[0]}].start")
    hit = _overlaps(p.goals, p.radii)
    if hit:
        raise InputError(f"parts[{hit[1]}].goal: overlaps parts[{hit[0]}].goal")
    for i in range(n):
        if np.hypot(*(p.robot_start - p.starts[i])) <= p.robot_radius + p.radii[i]:
            raise InputError(f"robot.start: overlaps parts[{i}].start")


# ---------------------------------------------------------------------------- file format


def _number(v: Any, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise InputError(f"{where}: expected a number, got {v!r}")
    if not math.isfinite(v):
        raise InputError(f"{where}: must be finite, got {v!r}")
    return float(v)


def _point(v: Any, where: str) -> list[float]:
    if not isinstance(v, (list, tuple)) or len(v) != 2:
        raise InputError(f"{where}: expected [x, y], got {v!r}")
    return [_number(v[0], f"{where}[0]"), _number(v[1], f"{where}[1]")]


def _mapping(v: Any, where: str, keys: set[str], required: set[str]) -> dict[str, Any]:
    if not isinstance(v, dict):
        raise InputError(f"{where}: expected a mapping, got {type(v).__name__}")
    unknown = sorted(set(v) - keys)
    if unknown:
        raise InputError(f"{where}.{unknown[0]}: unknown key (expected {', '.join(sorted(keys))})")
    missing = sorted(required - set(v))
    if missing:
        raise InputError(f"{where}.{missing[0]}: missing")
    return v


def check_name(name: Any, where: str = "name") -> str:
    """A study's or problem's name becomes file and directory names (runs/<name>, states/<name>.parquet):
    no path separator, and no leading dot (hidden files, `..`, and the temporary names of writes)."""
    if not isinstance(name, str) or not name or "/" in name or "\\" in name or name.startswith("."):
        raise InputError(f"{where}: expected a non-empty string without '/' that does not start with '.', "
                         f"got {name!r}")
    return name


def problem_from_mapping(data: Any, default_name: str = "problem") -> tuple[Problem, dict[str, Any]]:
    """Validate a parsed problem file; returns the Problem and its ``params`` mapping."""
    data = _mapping(data, "problem", _TOP_KEYS, {"workspace", "robot", "parts"})
    ws = data["workspace"]
    if isinstance(ws, dict):
        ws = _mapping(ws, "workspace", {"xmin", "xmax", "ymin", "ymax"}, {"xmin", "xmax", "ymin", "ymax"})
        box = [_number(ws[k], f"workspace.{k}") for k in ("xmin", "xmax", "ymin", "ymax")]
    elif isinstance(ws, (list, tuple)) and len(ws) == 4:
        box = [_number(x, f"workspace[{i}]") for i, x in enumerate(ws)]
    else:
        raise InputError("workspace: expected {xmin, xmax, ymin, ymax} or [xmin, xmax, ymin, ymax]")
    robot = _mapping(data["robot"], "robot", {"radius", "start"}, {"radius", "start"})
    parts = data["parts"]
    if not isinstance(parts, list):
        raise InputError(f"parts: expected a list, got {type(parts).__name__}")
    if not parts:
        raise InputError("parts: need at least one part")
    radii, starts, goals = [], [], []
    for i, part in enumerate(parts):
        part = _mapping(part, f"parts[{i}]", {"radius", "start", "goal"}, {"radius", "start", "goal"})
        radii.append(_number(part["radius"], f"parts[{i}].radius"))
        starts.append(_point(part["start"], f"parts[{i}].start"))
        goals.append(_point(part["goal"], f"parts[{i}].goal"))
    name = check_name(data.get("name", default_name))
    params = data.get("params", {}) or {}
    if not isinstance(params, dict):
        raise InputError("params: expected a mapping")
    Params.from_mapping(params)  # fail early on typos
    prob = Problem(
        box=np.array(box),
        robot_radius=_number(robot["radius"], "robot.radius"),
        robot_start=np.array(_point(robot["start"], "robot.start")),
        radii=np.array(radii),
        starts=np.array(starts),
        goals=np.array(goals),
        name=name,
    )
    return prob, params


def load_problem(path: Path) -> tuple[Problem, dict[str, Any]]:
    """Load and validate a problem file (YAML or JSON)."""
    return problem_from_mapping(read_structured(path), default_name=path.stem)


def problem_to_mapping(p: Problem, params: dict[str, Any] | None = None) -> dict[str, Any]:
    """The inverse of problem_from_mapping (for writing problem files and study.json)."""
    # tolist: the same Python floats as float() of each element, a tenth of the time (study.json
    # and the fingerprint map every run's problem before the first run starts: 0.2 s for 600 runs)
    starts, goals = p.starts.tolist(), p.goals.tolist()
    out: dict[str, Any] = {
        "name": p.name,
        "workspace": dict(zip(("xmin", "xmax", "ymin", "ymax"), p.box.tolist())),
        "robot": {"radius": p.robot_radius, "start": p.robot_start.tolist()},
        "parts": [{"radius": r, "start": s, "goal": g} for r, s, g in zip(p.radii.tolist(), starts, goals)],
    }
    if params:
        out["params"] = dict(params)
    return out
