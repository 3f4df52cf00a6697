"""The one-way house: no import cycle, the layers of pyproject.toml, one vocabulary with the kernels."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import grimp

from pipeline.engine import kernels as K
from pipeline.engine.simulate import _DERIVED, settings
from pipeline.model.params import METHODS as METHOD_NAMES
from pipeline.model.params import Params
from pipeline.solve import METHODS
from pipeline.trajectory import CAUSES, MODES, REASONS, Cause, Mode, Reason

ROOT = Path(__file__).resolve().parents[1]


def _cycles(graph: grimp.ImportGraph) -> list[list[str]]:
    """Every elementary cycle found by a depth-first search (imports inside functions included)."""
    found: list[list[str]] = []
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for n in sorted(graph.find_modules_directly_imported_by(m)):
            if state.get(n) == 1:
                found.append(stack[stack.index(n):] + [n])
            elif n not in state:
                visit(n)
        stack.pop()
        state[m] = 2

    for m in sorted(graph.modules):
        if m not in state:
            visit(m)
    return found


def test_no_import_cycle():
    graph = grimp.build_graph("pipeline")
    assert _cycles(graph) == []


def test_cycle_detector_sees_lazy_imports(tmp_path, monkeypatch):
    pkg = tmp_path / "circ"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("import circ.b\n")
    (pkg / "b.py").write_text("def f():\n    from circ import a\n    return a\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    assert _cycles(grimp.build_graph("circ")) == [["circ.a", "circ.b", "circ.a"]]


def test_layers_contract():
    lint = Path(sys.executable).with_name("lint-imports")
    proc = subprocess.run([str(lint)], cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout[-2000:]


def test_vocabulary_matches_kernel_codes():
    for mode in Mode:
        assert getattr(K, f"MODE_{mode.name}") == mode
    for reason in Reason:
        assert getattr(K, f"R_{reason.name}") == reason
    for cause in Cause:
        assert getattr(K, "C_" + ("NONE" if cause is Cause.NONE else cause.name)) == cause
    codes = {k: v for k, v in vars(K).items() if k.startswith(("R_", "C_", "MODE_")) and isinstance(v, int)}
    assert len(codes) == len(Mode) + len(Reason) + len(Cause)  # no kernel code without a name here
    assert len(MODES) == len(Mode) and len(REASONS) == len(Reason) and len(CAUSES) == len(Cause)
    assert REASONS[K.R_MOVE_NO_PROGRESS] == "move_no_progress" and CAUSES[K.C_CRITICAL] == "critical_point"


def test_settings_come_from_params_by_name():
    names = {f.name for f in dataclasses.fields(Params)}
    for field in K.Settings._fields:
        assert field in names or field in _DERIVED, field
    s = settings(Params(k3=31.0, variant="bounded", next_part="nearest", pi_budget_switches_per_part=2), 5)
    assert s.k3 == 31.0 and s.variant == K.VARIANT_BOUNDED and s.rule == K.RULE_NEAREST
    assert s.pi_budget_switches == 10


def test_every_method_is_dispatched():
    assert set(METHODS) == set(METHOD_NAMES)
