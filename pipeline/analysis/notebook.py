"""What the analysis notebooks (``analysis/*.py``) share: their parameters and figure display.

A notebook runs three ways: as a DVC stage (``python analysis/difficulty.py``), in the tests
(``runpy``, pointed at a small study) and in Jupyter (via jupytext, with the kernel's working
directory ``analysis/``). Its parameters therefore come from, in increasing priority:

1. the defaults written at the top of the notebook;
2. ``params.yaml`` of the project (found from the working directory upwards): the top-level
   ``study`` gives ``study_dir = runs/<study>``, the ``notebooks`` section any other key;
3. environment variables ``DISK_ASSEMBLY_<KEY>`` (e.g. ``DISK_ASSEMBLY_STUDY_DIR``).

Paths from 1 and 2 are relative to the project root, paths from 3 to the working directory.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from pipeline.errors import InputError

ENV_PREFIX = "DISK_ASSEMBLY_"
PARAMS_FILE = "params.yaml"
CLI_VARIABLES = ("DISK_ASSEMBLY_DAEMON", "DISK_ASSEMBLY_DAEMON_DIR")  # the command line's, not a notebook's


def project_root(start: Path | None = None) -> Path | None:
    """The nearest directory at or above ``start`` (default: cwd) holding params.yaml."""
    here = (start or Path.cwd()).resolve()
    for d in (here, *here.parents):
        if (d / PARAMS_FILE).is_file():
            return d
    return None


def _cast(text: str, default: Any, key: str) -> Any:
    if isinstance(default, bool):
        if text.lower() in ("1", "true", "yes", "on"):
            return True
        if text.lower() in ("0", "false", "no", "off", ""):
            return False
        raise InputError(f"{ENV_PREFIX}{key.upper()}={text!r}: expected true or false")
    if isinstance(default, (int, float)):
        try:
            return type(default)(text)
        except ValueError:
            raise InputError(f"{ENV_PREFIX}{key.upper()}={text!r}: expected a {type(default).__name__}") from None
    if isinstance(default, (list, tuple)):
        return [t.strip() for t in text.split(",") if t.strip()]
    return text


def parameters(defaults: dict[str, Any], paths: tuple[str, ...] = ("study_dir", "figures_dir", "results_dir"),
               environ: dict[str, str] | None = None) -> dict[str, Any]:
    """The notebook's parameters: ``defaults`` < params.yaml < environment (see module doc).

    Keys in ``paths`` come back as absolute ``Path`` objects. Run as a script (``python
    analysis/X.py``), the notebook's input errors (a missing table) end it in one line, exit 2,
    as the CLI's do, rather than in a traceback.
    """
    _one_line_input_errors()
    env: Mapping[str, str] = os.environ if environ is None else environ
    root = project_root()
    values: dict[str, Any] = dict(defaults)
    base = {k: root or Path.cwd() for k in values}
    if root is not None:
        try:
            data = yaml.safe_load((root / PARAMS_FILE).read_text(encoding="utf-8")) or {}
        except (OSError, yaml.YAMLError) as exc:
            raise InputError(f"{root / PARAMS_FILE}: not readable YAML ({str(exc).splitlines()[0]})") from None
        if "study_dir" in values and isinstance(data.get("study"), str):
            values["study_dir"] = f"runs/{data['study']}"
        section = data.get("notebooks") or {}
        values.update({k: v for k, v in section.items() if k in values})
    unknown = sorted(k for k in env if k.startswith(ENV_PREFIX) and k not in CLI_VARIABLES
                     and k[len(ENV_PREFIX):].lower() not in defaults)
    defaulted = [k for k in paths if k in defaults and ENV_PREFIX + k.upper() not in env]
    if unknown and defaulted:  # misspelt, or another notebook's name for it: this one reads its default instead
        import sys

        print(f"note: {', '.join(unknown)}: not a parameter of this notebook, ignored; it takes "
              f"{', '.join(ENV_PREFIX + k.upper() for k in defaults)}, and reads "
              f"{', '.join(f'{k} = {values[k]}' for k in defaulted)}", file=sys.stderr)
    for key, default in defaults.items():
        text = env.get(ENV_PREFIX + key.upper())
        if text is not None:
            values[key] = _cast(text, default, key)
            base[key] = Path.cwd()
    for key in paths:
        if key in values and values[key] is not None:
            p = Path(values[key])
            values[key] = p if p.is_absolute() else (base[key] / p).resolve()
    return values


def _one_line_input_errors() -> None:
    import sys

    if "ipykernel" in sys.modules or sys.excepthook is not sys.__excepthook__:  # Jupyter, or a hook of someone's
        return

    def hook(kind: type[BaseException], exc: BaseException, tb: Any) -> None:
        if issubclass(kind, InputError):
            sys.stdout.flush()
            print(f"error: {exc}", file=sys.stderr, flush=True)
            os._exit(2)
        sys.__excepthook__(kind, exc, tb)

    sys.excepthook = hook


def shown_path(path: Path) -> Path:
    """``path`` as a report should name it: from the project's root when it is inside it."""
    root = project_root()
    return path.relative_to(root) if root is not None and path.is_relative_to(root) else path


def show(fig: Any) -> None:
    """Display a Figure in Jupyter; do nothing elsewhere (scripts, DVC stages, tests)."""
    try:
        from IPython import get_ipython
        from IPython.display import Image, display
    except ImportError:
        return
    if get_ipython() is None:
        return
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    display(Image(data=buf.getvalue()))


def execute_ipynb(path: Path, out: Path, timeout: int = 600) -> Path:
    """Run a percent-format notebook in a Jupyter kernel and write the executed ``.ipynb``.

    Needs the ``notebooks`` extra (jupytext, nbclient, ipykernel). The kernel starts in the
    current directory, like ``python analysis/x.py``, so relative paths mean the same.
    """
    try:
        import jupytext
        from nbclient import NotebookClient
    except ImportError as exc:
        raise InputError(f"--ipynb needs the notebooks extra (pip install -e '.[notebooks]'): {exc}") from None
    nb = jupytext.read(path)
    NotebookClient(nb, timeout=timeout, kernel_name="python3", resources={"metadata": {"path": str(Path.cwd())}}
                   ).execute()
    out.parent.mkdir(parents=True, exist_ok=True)
    jupytext.write(nb, out)
    return out


def main(argv: list[str] | None = None) -> int:
    """``python -m pipeline.analysis.notebook NB.py ... [--ipynb DIR]``: run notebooks headless.

    As plain Python by default (fast, no Jupyter needed); with ``--ipynb DIR`` in a Jupyter
    kernel, writing the executed notebooks to DIR. ``-m`` puts the working directory first
    on sys.path, so the notebooks import this checkout's package, as the other stages do.
    """
    import argparse
    import runpy
    import sys
    import time

    ap = argparse.ArgumentParser(prog="python -m pipeline.analysis.notebook", description=main.__doc__)
    ap.add_argument("notebooks", nargs="+", type=Path)
    ap.add_argument("--ipynb", type=Path, default=None, help="execute in a kernel; write DIR/<name>.ipynb")
    args = ap.parse_args(argv)
    try:
        for nb in args.notebooks:
            if not nb.is_file():
                raise InputError(f"{nb}: no such notebook")
            t0 = time.perf_counter()
            if args.ipynb is None:
                runpy.run_path(str(nb), run_name="__main__")
            else:
                execute_ipynb(nb, args.ipynb / f"{nb.stem}.ipynb")
            print(f"ran {nb} in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
