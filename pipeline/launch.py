"""The ``disk-assembly`` console script: hand the command to this checkout's warm daemon if one
serves it (:mod:`pipeline.daemon_link`, a few milliseconds), or else run it here, cold."""

from __future__ import annotations

import os
import sys


def main() -> None:  # pragma: no cover - the console script
    from pipeline.daemon_link import ensure_std_fds, run_in_daemon

    ensure_std_fds()
    code = run_in_daemon(sys.argv[1:])
    if code is not None:
        os._exit(code)
    try:
        from pipeline.cli import main as cold
    except KeyboardInterrupt:  # Ctrl-C while the command's modules load: nothing has started
        os._exit(130)
    cold()
