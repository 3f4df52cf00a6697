"""Controller and integrator parameters.

One frozen dataclass so that a run is fully described by (problem, params, seed), and so
that every parameter lands as a column in ``runs.parquet``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

from pipeline.errors import InputError

# in the order of the kernel's codes (pipeline.engine.kernels VARIANT_* and RULE_*)
VARIANTS = ("corrected", "printed", "bounded")
NEXT_PART_RULES = ("steepest", "clear-path", "farthest", "round-robin", "nearest")
METHODS = ("reactive", "planner", "sequenced")


_INT_MAX = 2**62  # below int64's limit, so that a kernel's count + 1 cannot overflow either
_ZERO_OK = ("pi_budget_switches_per_part",)  # integer parameters where 0 means none


@dataclass(frozen=True)
class Params:
    """Parameters of the reactive scheme.

    Attributes:
        k1: exponent of gamma in the selection function phi (next-part).
        k2: exponent of gamma_m in the mate-part function phi_m.
        k3: exponent of gamma in the move-part function psi_m.
        k3_anneal: move-part starts with k3 * k3_anneal and halves it (down to k3) at each
            fixed point instead of stopping there; 1 (the paper) turns this off.
        k3_clear: move-part uses k3 * k3_clear for a part whose straight path to its goal is
            clear of other parts; 1 (the paper) turns this off.
        k2_retry: a blocked mate-part is retried once with k2 * k2_retry before the part
            becomes tabu; 1 (the paper) turns this off.
        goal_tol: a part is assembled within this distance of its goal.
        mate_tol: mating succeeds when the robot-part gap falls below this.
        progress_min: a move "achieved something" if the part moved more than
            min(progress_min, |b_m - d_m| / 2).
        h_init: first step of each continuous segment.
        h_min: a step below this means the flow is blocked at a critical point.
        h_max: the largest step.
        atol: local error tolerance of the Euler/Heun pair.
        dtol: largest turn of the descent direction over one step (radians).
        stall_window: steps over which net displacement is measured.
        stall_dist: net displacement below which a segment counts as stalled.
        switch_budget: the run ends after this many next-part selections.
        max_steps: the run ends after this many integration steps.
        max_segment_steps: a segment ends after this many steps.
        variant: the navigation functions: ``corrected`` (default), ``printed`` (beta_m
            exactly as in the paper) or ``bounded`` (Rimon-Koditschek gamma/(gamma^k+beta)^(1/k)).
        next_part: the next-part rule: ``steepest`` (the paper), ``clear-path``,
            ``farthest``, ``round-robin`` or ``nearest`` (see kernels.select_part).
        method: ``reactive`` (the paper's scheme), ``planner`` (the planning baseline) or
            ``sequenced`` (a discrete order executed by the same controllers, issue 10).
        policy: the policy these parameters are (a label, see pipeline.model.policies): the
            preset named, unless explicit changes to its defining keys (method, variant,
            next_part, ...) make them another policy's, or ``custom`` if they match none.
        log_arc: a state row is logged at least every ``log_arc`` of path.
        log_rel: a state row is logged before the chord loses this fraction of the arc.
        log_all: log every integration step (for tests of the safety property).
        pi_budget_switches_per_part: pi_budget is measured after this many switches per part.
        own_error: move-part's gamma is the towed part's own squared error to its target
            instead of the sum over all parts (used by the ``sequenced`` method; issue 10).
        seq_attempts: the ``sequenced`` method gives up on a part after this many failed
            placements (until another part is placed).
        seq_route: the ``sequenced`` method moves through waypoints of free-space roadmaps
            (the robot by goto segments, the towed part by move-part segments) and pushes each
            part into its goal from a staging point outside it.
        k_goto: exponent of the squared distance to the point in the goto controller.
        planner_work_s: the ``planner`` method's budget a run: its operations counted, each
            weighted by its CPU cost on a reference machine, in seconds of that machine
            (pipeline.baseline.work). It ends a run at the same point on every machine, so a
            run it ends is replayed bit for bit anywhere.
        planner_time_s: the ``planner`` method's CPU-time limit a run (this process's CPU
            time), a guard well above the work budget: a run it ends (``budget: time``)
            depends on the machine's speed.

    """

    k1: float = 32.0
    k2: float = 4.0
    k3: float = 24.0
    k3_anneal: float = 1.0
    k3_clear: float = 1.0
    k2_retry: float = 1.0
    goal_tol: float = 0.05
    mate_tol: float = 0.02
    progress_min: float = 0.25
    h_init: float = 0.1
    h_min: float = 1e-3
    h_max: float = 1.0
    atol: float = 1e-3
    dtol: float = 1.0
    stall_window: int = 50
    stall_dist: float = 1e-3
    switch_budget: int = 150
    max_steps: int = 2_000_000
    max_segment_steps: int = 200_000
    variant: str = "corrected"
    next_part: str = "steepest"
    method: str = "reactive"
    policy: str = "corrected"
    log_arc: float = 2.0
    log_rel: float = 0.01
    log_all: bool = False
    pi_budget_switches_per_part: int = 3
    own_error: bool = False
    seq_attempts: int = 3
    seq_route: bool = False
    k_goto: float = 4.0
    planner_work_s: float = 10.0
    planner_time_s: float = 60.0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.type == "float":
                if isinstance(v, bool) or not isinstance(v, (int, float)):
                    raise InputError(f"params.{f.name}: expected a number, got {v!r}")
                if not math.isfinite(v) or v <= 0:
                    raise InputError(f"params.{f.name}: must be a positive finite number, got {v!r}")
                object.__setattr__(self, f.name, float(v))
            elif f.type == "int":
                if isinstance(v, bool) or not isinstance(v, int) and not (
                    isinstance(v, float) and v.is_integer()
                ):
                    raise InputError(f"params.{f.name}: expected an integer, got {v!r}")
                if v < (0 if f.name in _ZERO_OK else 1):
                    raise InputError(f"params.{f.name}: must be at least {0 if f.name in _ZERO_OK else 1}, got {v!r}")
                if v > _INT_MAX:  # the kernels take int64: a larger count overflowed inside a worker
                    raise InputError(f"params.{f.name}: must be at most {_INT_MAX} (2^62), got {v!r}")
                object.__setattr__(self, f.name, int(v))
            elif f.type == "bool":
                if not isinstance(v, bool):
                    raise InputError(f"params.{f.name}: expected true or false, got {v!r}")
        if self.variant not in VARIANTS:
            raise InputError(f"params.variant: must be one of {', '.join(VARIANTS)}, got {self.variant!r}")
        if self.method not in METHODS:
            raise InputError(f"params.method: must be one of {', '.join(METHODS)}, got {self.method!r}")
        if self.next_part not in NEXT_PART_RULES:
            raise InputError(f"params.next_part: must be one of {', '.join(NEXT_PART_RULES)}, got {self.next_part!r}")
        if self.k2_retry < 1:
            raise InputError(f"params.k2_retry: must be at least 1 (1 = off), got {self.k2_retry!r}")
        if self.k3_clear < 1:
            raise InputError(f"params.k3_clear: must be at least 1 (1 = off), got {self.k3_clear!r}")
        if self.k3_anneal < 1:
            raise InputError(f"params.k3_anneal: must be at least 1 (1 = off), got {self.k3_anneal!r}")
        if self.h_min >= self.h_max:
            raise InputError("params.h_min: must be smaller than params.h_max")
        from pipeline.model.policies import label

        object.__setattr__(self, "policy", label(self.as_dict(), _DEFAULTS))

    @classmethod
    def from_mapping(cls, data: dict[str, Any], where: str = "params") -> Params:
        """Build from a user mapping, naming unknown keys (typos) in the error.

        A ``policy`` key applies that policy's preset first; explicit keys win over it.
        """
        if "policy" in data:
            from pipeline.model.policies import policy_overrides

            data = {**policy_overrides(str(data["policy"])), **{k: v for k, v in data.items() if k != "policy"}}
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise InputError(
                f"{where}.{unknown[0]}: unknown parameter (known: {', '.join(sorted(known))})"
            )
        return cls(**data)

    def replace(self, **changes: Any) -> Params:
        """A copy with ``changes``; a new ``policy`` brings its preset, explicit changes win."""
        base = self.as_dict()
        if "policy" in changes:
            from pipeline.model.policies import policy_overrides

            base.update(policy_overrides(str(changes["policy"])))
        base.update({k: v for k, v in changes.items() if k != "policy"})
        base["policy"] = changes.get("policy", self.policy)
        known = {f.name for f in fields(Params)}
        unknown = sorted(set(base) - known)
        if unknown:
            raise InputError(f"params.{unknown[0]}: unknown parameter (known: {', '.join(sorted(known))})")
        return Params(**base)

    def as_dict(self) -> dict[str, Any]:
        # every field is a number, a bool or a string: a flat copy is a deep one, and
        # dataclasses.asdict's recursion costs 0.2 ms a run in rows and sweeps
        return {name: getattr(self, name) for name in _FIELD_NAMES}


_FIELD_NAMES = tuple(f.name for f in fields(Params))
_DEFAULTS = {f.name: f.default for f in fields(Params)}


def parse_override(text: str, option: str = "--set") -> tuple[str, Any]:
    """Parse ``KEY=VALUE`` from the command line into a typed parameter change; errors name
    ``option``, the command-line option the text came from."""
    if "=" not in text:
        raise InputError(f"{option} {text!r}: expected KEY=VALUE, e.g. k3=32")
    key, raw = (s.strip() for s in text.split("=", 1))
    types = {f.name: f.type for f in fields(Params)}
    if key not in types:
        raise InputError(f"{option} {key}: unknown parameter (known: {', '.join(sorted(types))})")
    kind = types[key]
    try:
        if kind == "float":
            return key, float(raw)
        if kind == "int":
            try:
                return key, int(raw)
            except ValueError:  # 1e6: a whole number written as a float
                as_float = float(raw)
                if not as_float.is_integer():
                    raise
                return key, int(as_float)
        if kind == "bool":
            if raw.lower() not in ("true", "false", "1", "0", "yes", "no"):
                raise ValueError(raw)
            return key, raw.lower() in ("true", "1", "yes")
        return key, raw
    except ValueError:
        article = "an" if kind[0] in "aeiou" else "a"
        raise InputError(f"{option} {key}: expected {article} {kind}, got {raw!r}") from None
