"""Named policies: small, documented parameter presets that change one idea each.

A policy is applied on top of a study's parameters (``--policy NAME`` on simulate, or
``--grid policy=a,b,c`` on sweep) and recorded as ``params.policy`` in every run's row.
Every reactive policy keeps the safety property: safety comes from the integrator's
clearance-bounded steps, which no policy changes. ``planner`` is the sequential planning
baseline (:mod:`pipeline.baseline`), run on the same instances for the same metrics.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from pipeline.errors import InputError


@dataclass(frozen=True)
class Policy:
    name: str
    summary: str
    overrides: dict[str, Any]


POLICIES: dict[str, Policy] = {
    p.name: p
    for p in (
        Policy("corrected", "The paper's scheme with the fixes in the README's table 'where the printed paper "
               "needed fixing' (the default).", {}),
        Policy("printed", "beta_m exactly as printed: robot factor (r-b_i).(b_m-b_i)-rho_ri^2, product over all i.",
               {"variant": "printed"}),
        Policy("bounded", "Rimon-Koditschek bounded form gamma/(gamma^k+beta)^(1/k) for phi, phi_m and psi_m.",
               {"variant": "bounded"}),
        Policy("clear-path", "Next-part: parts whose straight tow to the goal is clear first, steepest among them.",
               {"next_part": "clear-path"}),
        Policy("farthest", "Next-part: the unplaced part farthest from its goal.", {"next_part": "farthest"}),
        Policy("round-robin", "Next-part: the unplaced parts in turn (a control for the steepest rule).",
               {"next_part": "round-robin"}),
        Policy("nearest", "Next-part: the unplaced part nearest to the robot.", {"next_part": "nearest"}),
        Policy("annealed", "Move-part starts goal-greedy (2 k3) and halves k3 at each fixed point instead of "
               "stopping.", {"k3_anneal": 2.0}),
        Policy("clear-greedy", "Move-part doubles k3 for a part whose straight path to its goal is clear.",
               {"k3_clear": 2.0}),
        Policy("sequenced", "Plan discretely, execute reactively: parts placed in the reverse of the goal "
               "assembly's peel order, parts standing on the next goal parked first, each step a mate-part and "
               "a move-part on the towed part's own error; replanned when a step fails.",
               {"method": "sequenced", "own_error": True, "k3": 24.0, "switch_budget": 400}),
        Policy("routed", "As sequenced, with routed motions: the robot reaches each part through waypoints of a "
               "roadmap of its free space (a goto controller: a navigation function with a point goal) and mates "
               "on the side opposite the tow; the part is towed through roadmap waypoints by move-part and pushed "
               "into its goal from a staging point outside it, the robot behind it; the next part is the first in the "
               "peel queue whose placement leaves every other part a path to its goal and the robot its reach.",
               {"method": "sequenced", "own_error": True, "k3": 24.0, "switch_budget": 400, "seq_route": True}),
        Policy("sequenced-sum", "As sequenced, but move-part keeps gamma summed over all parts (eq. 5): "
               "isolates the own-error cost.", {"method": "sequenced", "own_error": False, "switch_budget": 400}),
        Policy("planner", "The sequential planning baseline (pipeline.baseline): one part at a time along "
               "collision-free paths, ordered by a blocking graph, with buffer positions; when that greedy plan "
               "fails, the problem planned backwards (goals to starts, a stuck tail planned forwards) and played "
               "in reverse, then a search.",
               {"method": "planner"}),
    )
}


CUSTOM = "custom"  # the label of parameters that no policy's defining keys match

# What makes a policy the policy it is: a run whose parameters differ from its label's preset
# in one of these was run under another scheme (``--set method=planner`` under ``corrected``
# is the planner). Tuning keys (k1, k3, budgets, tolerances) are not among them: a sweep of k3
# under ``sequenced`` is still sequenced. The anneal and clear-greedy factors count as on or off.
DEFINING = ("method", "variant", "next_part", "own_error", "seq_route")
_ON_OFF = ("k3_anneal", "k3_clear")


def identity(values: dict[str, Any]) -> tuple[Any, ...]:
    """The defining keys of a set of parameter values (a mapping with every field). The planner
    uses none of the reactive scheme's: ``--set variant=printed`` does not make it another policy."""
    if values["method"] == "planner":
        return ("planner",)
    return (*(values[k] for k in DEFINING), *(float(values[k]) != 1.0 for k in _ON_OFF))


_IDENTITIES: dict[str, tuple[Any, ...]] = {}


def label(values: dict[str, Any], defaults: dict[str, Any]) -> str:
    """The policy these parameter values are: their ``policy`` label if its preset's defining keys
    match, else the one policy that does, else ``custom`` (a label that names a scheme the run did
    not follow is a wrong result in every table grouped by policy). ``defaults``: every
    parameter's default, which a preset changes."""
    if not _IDENTITIES:
        _IDENTITIES.update({name: identity({**defaults, **p.overrides}) for name, p in POLICIES.items()})
    own = identity(values)
    name = str(values.get("policy"))
    if _IDENTITIES.get(name) == own:
        return name
    matches = [n for n, ident in _IDENTITIES.items() if ident == own]
    return matches[0] if len(matches) == 1 else CUSTOM


def policy_overrides(name: str) -> dict[str, Any]:
    """The parameter changes of a policy, with its name recorded as ``policy``."""
    if name == CUSTOM:
        return {"policy": CUSTOM}
    if name not in POLICIES:
        raise InputError(f"policy {name!r}: unknown (known: {', '.join(POLICIES)})")
    return {**POLICIES[name].overrides, "policy": name}
