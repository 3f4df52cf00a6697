"""``serve``: Rerun's catalog server over a study's recordings."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated
from urllib.parse import quote

import typer

from pipeline.cli.common import err, out, user_errors


@user_errors
def serve(
    study_dir: Annotated[Path, typer.Argument(help="A study (or sweep) directory with recordings, e.g. runs/paper.")],
    bind: Annotated[str, typer.Option("--bind", help="Address the server listens on.")] = "127.0.0.1",
    port: Annotated[int, typer.Option("--port", min=0, max=65535, help="Port of the catalog server (0: any free one).")]
    = 51234,
    web: Annotated[bool, typer.Option("--web", help="Also serve the web viewer, opened on the study.")] = False,
    web_port: Annotated[int, typer.Option("--web-port", min=1, max=65535, help="HTTP port of --web.")] = 9090,
    open_viewer: Annotated[bool, typer.Option("--open", help="Open the native viewer on it (needs a display).")]
    = False,
    shot: Annotated[Path | None, typer.Option(
        "--screenshot", metavar="FILE.png", help="Render the study's table in a headless viewer to a PNG, then stop.")]
    = None,
) -> None:
    """Serve a study's recordings with Rerun's catalog server, until Ctrl-C.

    In the viewer ([bold]rerun rerun+http://127.0.0.1:51234[/bold], printed) the study is a table, one row
    per run with its properties as columns (goal, policy, success, switches, npl, rpl, ...), filterable,
    each row opening its recording. The dataset is named after the directory. Listens on 127.0.0.1
    unless --bind says otherwise. Stale recordings (not matching the tables) are refused.
    """
    import signal

    from pipeline.run.stopping import stoppable
    from pipeline.sinks import viewers

    server = viewers.catalog_server(study_dir, bind=bind, port=port)
    try:
        url = viewers.catalog_url(server, bind)
        name = viewers.dataset_name(study_dir)
        out.print(f"catalog: {url}  (dataset {name}: `rerun {url}`)", highlight=False, soft_wrap=True)
        if shot is not None:
            entry = f"{url}/entry/{server.client().get_dataset(name).id}"
            viewers.headless_screenshot(lambda vc: vc.open(entry), shot, then=lambda vc: time.sleep(4))
            err.print(f"wrote {shot}", highlight=False)
            return
        web_proc = None
        if web:
            web_proc = viewers.start_web_viewer_for(url, bind=bind, web_port=web_port)
            page = f"http://{viewers.connect_host(bind)}:{web_port}/?url={quote(url, safe='')}"
            out.print(f"web viewer: {page}", highlight=False, soft_wrap=True)
        if open_viewer:
            viewers.open_native_viewer(url)
        err.print("serving; press Ctrl-C to stop", highlight=False)
        with stoppable() as stop:  # SIGTERM, SIGHUP as Ctrl-C: the web viewer goes too, not orphaned
            try:
                while True:
                    time.sleep(3600)
            except KeyboardInterrupt:
                if web_proc is not None:
                    viewers.stop_process(web_proc)
    finally:
        viewers.shutdown_server(server)
    if stop.seen and stop.signum != signal.SIGINT:
        raise typer.Exit(stop.exit_code)
