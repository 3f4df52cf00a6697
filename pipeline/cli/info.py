"""``policies`` and ``studies``: what can be run."""

from __future__ import annotations

from rich.markup import escape

from pipeline.cli.common import out


def policies() -> None:
    """List the named policies (`simulate --policy NAME`, `sweep --grid policy=A,B`)."""
    from pipeline.model.policies import POLICIES

    for p in POLICIES.values():
        out.print(f"[bold]{p.name}[/]: {escape(p.summary)}", highlight=False)


def studies() -> None:
    """List the built-in studies."""
    from pipeline.model.study import builtin_studies, load_study

    for name in builtin_studies():
        st = load_study(name)
        out.print(f"[bold]{name}[/]: {len(st.runs)} runs. {st.description}", highlight=False)
