"""The planner's clock: work counted, not time measured.

A CPU-time limit ends a run wherever the machine's speed puts it, so the same instance can
assemble on one machine and not on another: the hard benchmark's fill-0.20 slice gave 54 of 80
at 10 s on the machine of 2026-12-15 and 43 of 80, with the same code, on that of 2026-12-17.
The work limit counts the operations the planner spends its time in, each weighted by what it
cost on a reference machine, so it ends a run at the same point everywhere and a run it ends
is replayed bit for bit anywhere.

The weights are microseconds of the reference machine (2026-12-17, the project's 2-core
x86_64 VM): a non-negative least-squares fit of CPU time on these counts, from every half
second of the planner's runs on the fill-0.20 slice. Over those 80 runs the work clock's
estimate of a run's CPU time is within 0.93-1.05 of the measured one for 80 % of them and
within 0.63-1.10 for all. A weight covers the Python around its operation too, which is why
a call can cost far more than its compiled loop.

When code under a weight gets cheaper, its weight drops by the saving measured on this kind of
machine, call for call on inputs recorded from the planner's own runs (2026-12-20: labelling
compiled, ``kernels.label8``, 172 -> 42 us a grid and 529 -> 141 us a pair-peel stack, so LABEL
254 -> 124 and PAIR_LABEL 1358 -> 970; the free mask's squared reaches cached, 10.8 us less a
mask of 17 pairs on average, so MASK_PAIR 5.10 -> 4.46; later on 2026-12-20: the free mask's walls tested
a row and a column at a time and each disk's blocked nodes found as one run a row, 36.6 -> 12.0 us
a mask of 15.1 pairs, so MASK_PAIR 4.46 -> 2.83; the peel's contact test exact without sampling
the circle, 192 -> 159 us, so CONTACT_FREEDOM 430 -> 397), so that the clock still tracks CPU
time. Savings in the Python between the counted operations (no weight of their own: vectorised
blocker scores, cached node distances, set intersections, one batched node query in
``Grid.reach``, counted apart as NEAR_POINT) scale every weight: the fill-0.20 slice planned with
the old weights, so the very same operations, took 251 and 275 s of CPU against 327-359 s for
the code before (2026-12-20, two and three runs, ``benchmarks/planner.md``), 0.70-0.84 of it;
every weight was multiplied by 0.91, which with the two cuts above charges that slice about
0.86 of its former work (by each weight's share of it): less than measured, so the clock errs
towards counting too much. ``benchmarks/fit_work.py`` fits the weights afresh and says how well
a set predicts a run's CPU time.

Meters are per context (``contextvars``), so plans in concurrent threads count apart, and
code outside ``metered`` charges nothing.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from contextvars import ContextVar

# microseconds of the reference machine per counted operation (see the module docstring)
SEARCH_NODE = 0.187  # a node a grid search reaches (searches answered by the memo are free)
LAYER_NODE = 0.431  # a node the layered search (the towing graph) reaches
MASK_PAIR = 2.58  # a (body disk, obstacle) pair of a free mask computed
LABEL = 112.8  # a component labelling of a grid computed
PAIR_LABEL = 882.7  # the pair peel's labelling of its stack of grasp layers
NEAR = 38.2  # a query of the grid nodes near a point
NEAR_POINT = 38.2  # a point of a batched query of the grid nodes near points (``Grid.reach``)
CLEAR = 76.9  # a Body.clear call (a batch of swept segments)
GAPS = 125.1  # a Body.gaps call
CONTACT_FREEDOM = 361.3  # a contact-freedom test of the placement peel
SPOT_POINT = 0.262  # a point of the open-spot gaps
CUT_TEST = 409.5  # the Python of the planner's cut test (``_Planner._shut_in``), beyond the operations above
TICK = 9.10  # a turn of the planner's loops (``_Planner._tick``)


class Meter:
    """Reference-machine microseconds of work charged so far."""

    __slots__ = ("us",)

    def __init__(self) -> None:
        self.us = 0.0

    @property
    def seconds(self) -> float:
        return self.us / 1e6


_METER: ContextVar[Meter | None] = ContextVar("pipeline.baseline.work", default=None)


def charge(us: float) -> None:
    """Add ``us`` to the current meter, if any."""
    meter = _METER.get()
    if meter is not None:
        meter.us += us


@contextlib.contextmanager
def metered() -> Iterator[Meter]:
    """A fresh meter that every ``charge`` in this context adds to, until the block ends; its
    total then goes to the meter around it, if any (so a caller can meter a ``plan``)."""
    outer = _METER.get()
    meter = Meter()
    token = _METER.set(meter)
    try:
        yield meter
    finally:
        _METER.reset(token)
        if outer is not None:
            outer.us += meter.us
