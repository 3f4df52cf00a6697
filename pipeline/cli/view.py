"""``view``: open a run's recording in the Rerun viewer (a window, the web viewer, or a PNG)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated

import typer

from pipeline.cli.common import err, user_errors
from pipeline.errors import InputError


@user_errors
def view(
    target: Annotated[Path, typer.Argument(
        help="A recording (.rrd), a study directory with --run RUN_ID, or STUDY_DIR/RUN_ID, e.g. runs/paper/a-07.")],
    run_ids: Annotated[list[str] | None, typer.Option(
        "--run", help="The run(s), when TARGET is a study directory (repeatable; several open in one viewer).")] = None,
    goals: Annotated[list[str] | None, typer.Option(
        "--goal", help="With a study directory: every run of this goal (repeatable).")] = None,
    shot: Annotated[Path | None, typer.Option(
        "--screenshot", metavar="FILE.png", help="Render headless to a PNG instead of opening a window (one run: under xvfb-run; several: the viewer's headless mode; both need Mesa's software Vulkan).")] = None,
    size: Annotated[str, typer.Option("--size", help="Window size of the viewer, WIDTHxHEIGHT in points (a one-run --screenshot has twice as many pixels each way: the viewer renders at scale 2 under Xvfb).")] = "1600x900",
    web: Annotated[bool, typer.Option("--web", help="Serve the web viewer instead of opening a window (no display needed).")] = False,
    bind: Annotated[str, typer.Option("--bind", help="Address the viewer's server listens on.")] = "127.0.0.1",
    web_port: Annotated[int, typer.Option("--web-port", min=1, max=65535, help="HTTP port of --web.")] = 9090,
    port: Annotated[int, typer.Option("--port", min=1, max=65535, help="gRPC port of --web.")] = 9876,
) -> None:
    """Open a run's recording, or several runs of a study, in the Rerun viewer shipped with rerun-sdk.

    [bold]disk-assembly view runs/paper/a-07[/bold] opens runs/paper/recordings/a-07.rrd; so do
    [bold]view runs/paper --run a-07[/bold] and [bold]view runs/paper/recordings/a-07.rrd[/bold].
    With --screenshot FILE.png the viewer renders the end of the run headless (Xvfb and a software
    renderer) and exits: for reports and tests. [bold]view runs/paper[/bold] (every run),
    [bold]view runs/paper --goal f[/bold] or [bold]--run a-07 --run f-16[/bold] open several runs in one
    viewer, with the recordings list shown (one layout for all of them).
    """
    import signal
    import subprocess
    import tempfile

    from pipeline.run.stopping import stoppable
    from pipeline.sinks import viewers

    several = target.is_dir() and (bool(goals) or len(run_ids or []) != 1)
    if several and not run_ids and not goals and len(list((target / "recordings").glob("*.rrd"))) == 1:
        several = False  # a study with one recording: that one
    if goals and not target.is_dir():
        raise InputError("--goal: only with a study directory")
    if several:
        paths = viewers.resolve_study_recordings(target, run_ids, goals)
    else:
        paths = [viewers.resolve_recording(target, run_ids[0] if run_ids else None)]
    path = paths[0]
    try:
        w, h = (int(v) for v in size.lower().split("x"))
        if w < 100 or h < 100:
            raise ValueError
    except ValueError:
        raise InputError(f"--size {size}: expected WIDTHxHEIGHT, e.g. 1600x900") from None
    if shot is not None:
        if shot.suffix.lower() != ".png":
            raise InputError(f"--screenshot {shot}: expected a .png file name")
        if len(paths) > 1:  # a headless viewer, shot once it has loaded them all
            with tempfile.TemporaryDirectory(prefix="disk-assembly-view-") as d:
                viewers.screenshot_many(paths, viewers.layout_file(target, Path(d)), shot, size=(w, h))
        else:
            viewers.screenshot(path, shot, size=(w, h))
        err.print(f"wrote {shot}", highlight=False)
        return
    exe = viewers.viewer_executable()
    if web:
        if port == web_port:
            raise InputError(f"--port {port} and --web-port {web_port}: the viewer's gRPC and HTTP ports must differ")
        if viewers.port_in_use(bind, port):
            raise InputError(f"--port {port}: already in use on {viewers.connect_host(bind)}; pick another port")
    scratch = tempfile.TemporaryDirectory(prefix="disk-assembly-view-")
    inputs = [str(p) for p in paths]
    if len(paths) > 1:
        inputs.append(str(viewers.layout_file(target, Path(scratch.name))))
    if web:
        grpc = f"rerun+http://{viewers.connect_host(bind)}:{port}/proxy"
        url = viewers.web_viewer_url(grpc, web_port)
        try:
            inner, _ = viewers.serve_web_page(bind, web_port, grpc)  # the page stays on this machine
        except BaseException:
            scratch.cleanup()
            raise
        err.print(f"web viewer: {url}  (press Ctrl-C to stop)", highlight=False, soft_wrap=True)
        cmd = [exe, "--serve-web", "--bind", bind, "--port", str(port), "--web-viewer-port", str(inner), *inputs]
    else:
        if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            scratch.cleanup()
            raise InputError("no display (DISPLAY is not set): use --web, or --screenshot FILE.png")
        # an open viewer on the default port is handed the file; otherwise a new one listens on 127.0.0.1
        cmd = [exe, "--bind", bind, "--window-size", f"{w}x{h}", *inputs]
    if len(paths) > 1:
        err.print(f"opening {len(paths)} runs of {target}", highlight=False)
    # SIGTERM and SIGHUP as Ctrl-C: the viewer (our child) goes with this command, not left
    # orphaned holding its port, and the scratch directory is removed
    with stoppable() as stop:
        try:
            # the web viewer's INFO lines name its private port, not the URL printed above
            env = {**viewers.viewer_env(), "RUST_LOG": os.environ.get("RUST_LOG", "warn")} if web else viewers.viewer_env()
            rc = subprocess.call(cmd, env=env)
        except KeyboardInterrupt:
            rc = 0
        finally:
            scratch.cleanup()
    if stop.seen and stop.signum != signal.SIGINT:
        raise typer.Exit(stop.exit_code)
    if rc not in (0, 130, -2):
        raise typer.Exit(1)
