"""Viewers: the Rerun viewer and web-viewer servers this project starts, and opening recordings.

This module does not import rerun (nor modules that do) at the top: a parent that held
rerun's runtime when it forked its workers crashed on Ctrl-C (exit -11 instead of 130,
tests/test_resume.py). The local pool's workers now fork from a server process instead
(``pipeline.run.executors.LocalExecutor``), but commands that only check a viewer still
should not pay for importing rerun.

The viewer is the `rerun` binary shipped in the rerun-sdk wheel. We start it ourselves,
rather than with rr.spawn, so its server listens on the address we choose (the binary's
default is 0.0.0.0, every interface).
"""

from __future__ import annotations

import atexit
import contextlib
import os
import shutil
import socket
import subprocess
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any
from urllib.parse import quote

from pipeline import io
from pipeline.errors import InputError


def viewer_executable() -> str:
    """The `rerun` binary of the installed rerun-sdk (the same version as the SDK)."""
    import rerun_cli

    exe = Path(rerun_cli.__file__).parent / "rerun"
    if exe.exists():
        return str(exe)
    found = shutil.which("rerun")
    if found is None:
        raise InputError("the Rerun viewer binary is missing: reinstall rerun-sdk")
    return found


_CONFIG_HOME: list[str] = []


def _private_config_home() -> str:
    """An XDG config home holding only ``rerun/analytics.json`` with analytics off, for the
    viewers and servers this project starts (the user's own Rerun configuration is untouched)."""
    if not _CONFIG_HOME:
        import json

        home = tempfile.mkdtemp(prefix="disk-assembly-rerun-config-")
        atexit.register(shutil.rmtree, home, True)
        cfg = Path(home) / "rerun" / "analytics.json"
        cfg.parent.mkdir()
        cfg.write_text(json.dumps({"analytics_enabled": False, "analytics_id": "0" * 32, "metadata": {},
                                   "config_file_path": str(cfg), "data_dir_path": str(Path(home) / "data")}))
        _CONFIG_HOME.append(home)
    return _CONFIG_HOME[0]


def viewer_env() -> dict[str, str]:
    """The environment of every viewer and server process: Rerun's analytics off (its config
    read from a private XDG_CONFIG_HOME), no first-run banner (RERUN_APP_ONLY)."""
    return {**os.environ, "RERUN_APP_ONLY": "true", "XDG_CONFIG_HOME": _private_config_home()}


def free_port(host: str = "127.0.0.1") -> int:
    with socket.socket() as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def serve_web_page(bind: str, web_port: int, grpc: str) -> tuple[int, Any]:
    """The page goes through the offline proxy (:mod:`pipeline.sinks.offline`): the viewer binary
    serves it on a private port; the proxy listens on ``bind:web_port``. Returns (the private
    port, the proxy server)."""
    from pipeline.sinks.offline import start_offline_proxy

    inner = free_port()
    try:
        proxy = start_offline_proxy(inner, bind, web_port, grpc)
    except OSError as exc:
        raise InputError(f"--web-port {web_port}: cannot listen on {bind} ({exc.strerror})") from None
    atexit.register(proxy.shutdown)
    return inner, proxy


def grpc_url(addr: str) -> str:
    """``PORT``, ``HOST:PORT`` or a full ``rerun+http://HOST:PORT/proxy`` URL -> the URL."""
    a = addr.strip()
    if "://" in a:
        if not a.startswith(("rerun://", "rerun+http://", "rerun+https://")) or not a.rstrip("/").endswith("/proxy"):
            raise InputError(f"--connect {addr}: expected PORT, HOST:PORT or rerun+http://HOST:PORT/proxy")
        return a
    host, _, port = a.rpartition(":")
    if not port.isdigit() or not 0 < int(port) < 65536:
        raise InputError(f"--connect {addr}: expected PORT, HOST:PORT or rerun+http://HOST:PORT/proxy")
    return f"rerun+http://{host or '127.0.0.1'}:{port}/proxy"


def _host_port(url: str) -> tuple[str, int]:
    netloc = url.split("://", 1)[1].split("/", 1)[0]
    host, _, port = netloc.rpartition(":")
    return host.strip("[]"), int(port) if port.isdigit() else 443


def _listening(host: str, port: int, timeout: float = 0.5) -> bool:
    try:
        with socket.create_connection((host, port), timeout=timeout):
            return True
    except OSError:
        return False


def port_in_use(bind: str, port: int) -> bool:
    """Whether something listens on ``port`` where a server bound to ``bind`` would be reached."""
    return _listening(connect_host(bind), port)


def viewer_answers(url: str) -> bool:
    """Whether the viewer at gRPC ``url`` still listens: a run streamed to one that has gone
    waits 5 s in Rerun's shutdown, so a closed viewer window made every later run 5 s long."""
    return _listening(*_host_port(url), timeout=0.5)


def check_viewer(addr: str) -> str:
    """The gRPC URL for ``--connect ADDR``, after checking something listens there."""
    url = grpc_url(addr)
    host, port = _host_port(url)
    if not _listening(host, port, timeout=2.0):
        raise InputError(f"--connect {addr}: nothing listens at {host}:{port} (start a viewer with `rerun`, "
                         "or use --spawn / --serve-web)")
    return url


def connect_host(bind: str) -> str:
    return "127.0.0.1" if bind in ("0.0.0.0", "", "::") else bind


def start_viewer(*, web: bool, bind: str = "127.0.0.1", port: int = 9876, web_port: int = 9090,
                 timeout: float = 30.0) -> tuple[subprocess.Popen[bytes] | None, str]:
    """Start a native viewer (``web=False``) or a web-viewer server; return it and its gRPC URL.

    A native viewer is detached: it stays open after the study. A web server is our child and
    is stopped when this process exits (``serve_until_interrupted`` keeps it up until Ctrl-C).
    If a native viewer already listens on ``port`` it is reused, as ``rr.spawn`` would.
    """
    host = connect_host(bind)
    url = f"rerun+http://{host}:{port}/proxy"
    if _listening(host, port):
        if web:
            raise InputError(f"--port {port}: already in use on {host}; pick another port")
        return None, url
    if not web and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise InputError("--spawn: no display (DISPLAY is not set); use --serve-web and open the printed URL, "
                         "or record and use `disk-assembly view RUN --screenshot FILE.png`")
    cmd = [viewer_executable(), "--bind", bind, "--port", str(port)]
    if web:
        inner, _ = serve_web_page(bind, web_port, url)
        cmd += ["--serve-web", "--web-viewer-port", str(inner)]
    else:
        cmd += ["--expect-data-soon"]
    log = tempfile.TemporaryFile()
    proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                            env=viewer_env(), start_new_session=not web)
    deadline = time.monotonic() + timeout
    while not _listening(host, port, timeout=0.2):
        if proc.poll() is not None or time.monotonic() > deadline:
            if proc.poll() is None:
                proc.terminate()
            log.seek(0)
            lines = [ln for ln in log.read().decode(errors="replace").splitlines() if ln.strip()]
            why = lines[-1].strip() if lines else f"exit status {proc.returncode}"
            raise InputError(f"the Rerun viewer did not start: {why[:300]}")
        time.sleep(0.1)
    if web:
        atexit.register(_stop, proc)
    return proc, url


def _stop(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()


def web_viewer_url(grpc: str, web_port: int) -> str:
    host, _ = _host_port(grpc)
    return f"http://{host}:{web_port}/?url={quote(grpc, safe='')}"


def serve_until_interrupted(proc: subprocess.Popen[bytes], grpc: str, say: Callable[[str], Any],
                            web_port: int = 9090) -> None:
    """Keep the web-viewer server (and the runs it buffers) up until Ctrl-C."""
    say(f"still serving the web viewer at {web_viewer_url(grpc, web_port)}; press Ctrl-C to stop")
    try:
        proc.wait()
    except KeyboardInterrupt:
        pass
    finally:
        _stop(proc)


def replay_hint(study_dir: Path, run_ids: list[str], then: str) -> str:
    """How to get ``then`` (a command showing the runs) working from what ``study_dir`` holds.

    A hint that names a command which can only fail (a viewer on a recording never made, ``log``
    without states) sends the user round in circles, so the hint says what is missing first.
    """
    if all((study_dir / "recordings" / f"{r}.rrd").exists() for r in run_ids):
        return f"`{then}`"
    if all((study_dir / "states" / f"{r}.parquet").exists() for r in run_ids):
        only = "".join(f" --run {r}" for r in run_ids)
        return f"`disk-assembly log {study_dir}{only}`, then `{then}`"
    none = [r for r in run_ids if not (study_dir / "states" / f"{r}.parquet").exists()]
    kept_any = (study_dir / "states").is_dir() and any((study_dir / "states").glob("*.parquet"))
    which = f"{study_dir} has no states table of {', '.join(none)}" if kept_any else f"{study_dir} kept no states"
    return (f"`{then}` once recorded: {which}, so run the `simulate` or `sweep` that wrote it again with "
            "--states --record (the runs without them are simulated again)")


def resolve_recording(target: Path, run_id: str | None = None, *, fresh: bool = True) -> Path:
    """A recording from ``RUN.rrd``, ``STUDY_DIR --run RUN_ID`` or ``STUDY_DIR/RUN_ID``; checked readable
    and (``fresh``) matching its study's tables, if it is in a study directory."""
    if target.is_file():
        if run_id is not None:
            raise InputError(f"--run {run_id}: not needed with a recording file ({target})")
        path = target
    elif target.suffix == ".rrd":
        in_study = target.parent.name == "recordings"
        hint = f"disk-assembly log {target.parent.parent}" if in_study else "disk-assembly log STUDY_DIR"
        raise InputError(f"{target}: missing (make it with `{hint}`)")
    else:
        if run_id is not None and not target.is_dir() and run_id != target.name:  # opened the other one, unsaid
            raise InputError(f"--run {run_id}: {target} names run {target.name} already; give one of them "
                             f"(several runs: {target.parent} --run {target.name} --run {run_id})")
        study_dir, rid = (target, run_id) if target.is_dir() else (target.parent, target.name)
        if not (study_dir / "runs.parquet").exists() and not (study_dir / "recordings").is_dir():
            raise InputError(f"{target}: no such recording or study directory")
        have = sorted(p.stem for p in (study_dir / "recordings").glob("*.rrd"))
        if rid is None:
            if len(have) != 1:
                some = ", ".join(have[:5]) + (", ..." if len(have) > 5 else "")
                raise InputError(f"{target}: a study directory; choose a run with --run RUN_ID"
                                 + (f" ({some})" if have else " (it has no recordings yet)"))
            rid = have[0]
        path = study_dir / "recordings" / f"{rid}.rrd"
        if not path.exists():
            known = set()
            if (study_dir / "runs.parquet").exists():
                known = set(io.read_table(study_dir / "runs.parquet")["run_id"].astype(str))
            if known and rid not in known:
                raise InputError(f"{rid}: no such run in {study_dir}")
            view = f"disk-assembly view {study_dir / rid}"
            raise InputError(f"{path}: missing; make it with {replay_hint(study_dir, [rid], view)}")
    check_recording(path)
    if fresh:
        from pipeline.sinks.logstage import check_fresh  # not at the top: rerun only when needed

        check_fresh(path)
    return path


def check_recording(path: Path) -> None:
    """One line instead of a viewer error window when the file is not a (whole) recording."""
    from rerun.chunk import RrdReader

    with path.open("rb") as f:
        magic = f.read(4)
    if magic not in (b"RRF2", b"RRF0", b"RRIS"):
        raise InputError(f"{path}: not a Rerun recording")
    try:
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            found = RrdReader(path).recordings()
    except Exception as exc:  # noqa: BLE001 - any reader failure means a damaged file
        raise InputError(f"{path}: not a readable Rerun recording ({str(exc).splitlines()[0]})") from None
    if not found:
        raise InputError(f"{path}: holds no recording")


def screenshot(recording: Path, png: Path, *, size: tuple[int, int] = (1600, 900), timeout: float = 180.0) -> None:
    """Render ``recording`` headless to ``png`` with the shipped viewer under Xvfb (software GL).

    The default blueprint follows the newest data, so the shot shows the end of the run. The
    virtual screen is wider than the window so the pointer (at the screen centre) does not
    hover over a view. Written atomically like every other output.
    """
    xvfb = shutil.which("xvfb-run")
    if xvfb is None:
        raise InputError("--screenshot needs xvfb-run (a virtual X display): install it, e.g. `apt-get install "
                         "xvfb xauth mesa-vulkan-drivers libgl1-mesa-dri libegl1 libvulkan1`")
    w, h = size
    png.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f".{png.stem}.", suffix=".tmp.png", dir=png.parent)
    os.close(fd)
    tmp = Path(name)
    tmp.unlink()
    try:
        with tempfile.TemporaryDirectory(prefix="rerun-xdg-") as xdg:
            env = {**viewer_env(), "RUST_LOG": "error", "XDG_RUNTIME_DIR": xdg}  # RUST_LOG: no warning toasts
            # --new: a viewer already listening on the default port would otherwise be handed the
            # file, and this one would exit without a screenshot
            cmd = [xvfb, "-a", "-s", f"-screen 0 {2 * w + 200}x{h + 100}x24", viewer_executable(),
                   "--bind", "127.0.0.1", "--new", "--screenshot-to", str(tmp), "--window-size", f"{w}x{h}",
                   str(recording)]
            try:
                proc = subprocess.run(cmd, env=env, stdin=subprocess.DEVNULL, capture_output=True, timeout=timeout)
            except subprocess.TimeoutExpired:
                raise InputError(f"--screenshot: the viewer took more than {timeout:.0f} s") from None
        if proc.returncode != 0 or not tmp.exists() or tmp.stat().st_size == 0:
            lines = [ln for ln in proc.stderr.decode(errors="replace").splitlines() if ln.strip()]
            why = lines[-1].strip() if lines else f"exit status {proc.returncode}"
            raise InputError(f"--screenshot: the viewer could not render {recording}: {why[:300]}")
        os.replace(tmp, png)
    finally:
        tmp.unlink(missing_ok=True)


def dataset_name(study_dir: Path) -> str:
    """The catalog dataset a study's recordings are served as: the directory's name."""
    import re

    return re.sub(r"[^A-Za-z0-9_.-]+", "_", study_dir.resolve().name) or "study"


def check_study_recordings(study_dir: Path) -> list[Path]:
    """A study's recordings, all matching its tables (else one line naming how to rebuild them)."""
    if not (study_dir / "runs.parquet").exists():
        raise io.no_tables(study_dir)
    from pipeline.sinks.logstage import LEFTOVER, LEFTOVER_HINT, stale_recordings

    paths = sorted((study_dir / "recordings").glob("*.rrd"))
    if not paths:
        raise InputError(f"{study_dir}: no recordings (make them with `disk-assembly log {study_dir}`)")
    have = {p.stem for p in paths}
    # the study's runs, not the files there: a deleted recording left its run out of the catalog unsaid
    missing = [r for r in io.read_table(study_dir / "runs.parquet")["run_id"].astype(str) if r not in have]
    if missing:
        more = f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""
        raise InputError(f"{study_dir / 'recordings' / (missing[0] + '.rrd')}: missing{more}; make them with "
                         f"`disk-assembly log {study_dir}`")
    stale = stale_recordings(study_dir)
    leftovers = [rid for rid, why in stale if why == LEFTOVER]
    if leftovers:  # log rebuilds the study's runs, never removes a file: say what will work
        more = f" (and {len(leftovers) - 1} more)" if len(leftovers) > 1 else ""
        raise InputError(f"{study_dir / 'recordings' / (leftovers[0] + '.rrd')}: {LEFTOVER}{more}, a leftover of "
                         f"other tables: {LEFTOVER_HINT}")
    if stale:
        rid, why = stale[0]
        more = f" (and {len(stale) - 1} more)" if len(stale) > 1 else ""
        raise InputError(f"{study_dir / 'recordings' / (rid + '.rrd')}: stale: {why}{more}; rebuild them with "
                         f"`disk-assembly log {study_dir}`")
    return paths


def catalog_server(study_dir: Path, *, bind: str = "127.0.0.1", port: int = 0) -> Any:
    """Rerun's catalog server over a study's recordings, one dataset named after the study
    (``rr.server.Server``; a context manager, stopped on exit). Checks freshness first."""
    import warnings

    import rerun as rr

    check_study_recordings(study_dir)
    if port and _listening(connect_host(bind), port):
        raise InputError(f"--port {port}: already in use on {connect_host(bind)}; pick another port")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # footer-less recordings: the reader says so, the server reads them
        try:
            return rr.server.Server(host=bind, port=port or None,
                                    datasets={dataset_name(study_dir): str(study_dir / "recordings")})
        except ValueError as exc:  # the server takes IP addresses only
            raise InputError(f"--bind {bind}: {str(exc).splitlines()[0]} (give an IP address, e.g. "
                             "127.0.0.1 or 0.0.0.0)") from None


def catalog_url(server: Any, bind: str) -> str:
    """``rerun+http://HOST:PORT`` of a running catalog server (the host a client can connect to)."""
    port = int(server.url().rstrip("/").rsplit(":", 1)[1])
    return f"rerun+http://{connect_host(bind)}:{port}"


def start_web_viewer_for(url: str, *, bind: str = "127.0.0.1", web_port: int = 9090,
                         timeout: float = 30.0) -> subprocess.Popen[bytes]:
    """The web viewer (shipped ``rerun`` binary) serving its page on ``bind:web_port`` through the
    offline proxy (the page stays on this machine), opening ``url``."""
    host = connect_host(bind)
    if _listening(host, web_port):
        raise InputError(f"--web-port {web_port}: already in use on {host}; pick another port")
    inner, _ = serve_web_page(bind, web_port, url)
    cmd = [viewer_executable(), "--serve-web", "--bind", bind, "--web-viewer-port", str(inner), url]
    proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env=viewer_env())
    deadline = time.monotonic() + timeout
    while not _listening("127.0.0.1", inner, timeout=0.2):
        if proc.poll() is not None or time.monotonic() > deadline:
            _stop(proc)
            raise InputError(f"the web viewer did not start on {host}:{web_port} (its own port {inner})")
        time.sleep(0.1)
    atexit.register(_stop, proc)
    return proc


def open_native_viewer(url: str) -> None:
    """A native viewer window on ``url`` (detached; needs a display)."""
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise InputError("--open: no display (DISPLAY is not set); use --web and open the printed URL")
    subprocess.Popen([viewer_executable(), url], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                     stderr=subprocess.DEVNULL, env=viewer_env(), start_new_session=True)


def resolve_study_recordings(study_dir: Path, run_ids: list[str] | None = None,
                             goals: list[str] | None = None) -> list[Path]:
    """The recordings of a study chosen by run ids and/or goals (all of them if neither), each
    checked readable and matching the study's tables."""
    if not (study_dir / "runs.parquet").exists():
        raise io.no_tables(study_dir)
    runs = io.read_table(study_dir / "runs.parquet")
    ids = runs["run_id"].astype(str).tolist()
    if not ids:
        raise InputError(f"{study_dir}: holds no runs yet (its runs.parquet is empty)")
    if run_ids:
        bad = [r for r in run_ids if r not in set(ids)]
        if bad:
            raise InputError(f"--run {bad[0]}: no such run in {study_dir}")
    if goals:
        have = set(runs["goal"].astype(str))
        bad = [g for g in goals if g not in have]
        if bad:
            raise InputError(f"--goal {bad[0]}: no such goal in {study_dir} ({', '.join(sorted(have))})")
    chosen = [r for r, g in zip(ids, runs["goal"].astype(str), strict=True)
              if (not run_ids or r in run_ids) and (not goals or g in goals)]
    if not chosen:
        raise InputError(f"{study_dir}: no run is both in --run and in --goal")
    paths = []
    for rid in chosen:
        path = study_dir / "recordings" / f"{rid}.rrd"
        if not path.exists():
            view = f"disk-assembly view {study_dir / rid}"
            raise InputError(f"{path}: missing; make it with {replay_hint(study_dir, [rid], view)}")
        paths.append(path)
    from pipeline.sinks.logstage import stale_recordings

    stale = dict(stale_recordings(study_dir))
    for p in paths:
        if p.stem in stale:
            raise InputError(f"{p}: stale: {stale[p.stem]}; rebuild it with "
                             f"`disk-assembly log {study_dir} --run {p.stem}`")
        check_recording(p)
    return paths


def layout_file(study_dir: Path, directory: Path) -> Path:
    """A layout (.rbl) for several of a study's runs in one viewer: the recordings' own layout with
    the recordings list shown; the viewer applies it to every recording of the application."""
    from pipeline.sinks.recording import APPLICATION_ID, blueprint

    runs = io.read_table(study_dir / "runs.parquet")
    box = tuple(float(runs[k].iloc[0]) for k in ("ws_xmin", "ws_xmax", "ws_ymin", "ws_ymax"))
    path = directory / "layout.rbl"
    blueprint(box, recordings_list=True).save(APPLICATION_ID, str(path))
    return path


def screenshot_many(recordings: list[Path], layout: Path | None, png: Path, *,
                    size: tuple[int, int] | None = None, timeout: float = 180.0) -> None:
    """Render several recordings, loaded in one headless viewer (software Vulkan, no X display),
    to ``png``, once the viewer reports that nothing is loading any more (no fixed delay)."""
    def load(vc: Any) -> None:
        if layout is not None:
            vc.open(str(layout), navigate=False)
        vc.open([str(p) for p in recordings])  # shows the last one

    def show_list(vc: Any) -> None:
        # the .rbl does not override a recording's own layout here: show the recordings list directly
        bp = vc.get_blueprint(of="recording").blueprint
        bp.setdefault("/blueprint_panel", {}).setdefault("PanelBlueprint", {})["state"] = "Expanded"
        vc.set_blueprint(bp, of="recording")

    headless_screenshot(load, png, expect=len(recordings), then=show_list, size=size, timeout=timeout)


def headless_screenshot(load: Callable[[Any], None], png: Path, *, expect: int = 0,
                        then: Callable[[Any], None] | None = None, size: tuple[int, int] | None = None,
                        timeout: float = 180.0) -> None:
    """Start a headless viewer on 127.0.0.1, ``load(client)``, wait until it reports nothing loading
    (and ``expect`` recordings), ``then(client)``, and save its screenshot to ``png`` (atomically)."""
    from rerun.experimental import ViewerClient

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    png.parent.mkdir(parents=True, exist_ok=True)
    with io.atomic_path(png, suffix=".tmp.png") as tmp, tempfile.TemporaryDirectory(prefix="rerun-xdg-") as xdg:
        # started here rather than by ViewerClient.spawn, which listens on every interface
        cmd = [viewer_executable(), "--headless", "--hide-welcome-screen", "--bind", "127.0.0.1", "--port", str(port)]
        if size is not None:  # else the headless viewer's own 1920x1080
            cmd += ["--window-size", f"{size[0]}x{size[1]}"]
        proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                env={**viewer_env(), "XDG_RUNTIME_DIR": xdg})
        deadline = time.monotonic() + 30
        while not _listening("127.0.0.1", port, timeout=0.2):
            if proc.poll() is not None or time.monotonic() > deadline:
                _stop(proc)
                raise InputError("--screenshot: the headless viewer did not start (it needs Mesa's software Vulkan: "
                                 "apt-get install mesa-vulkan-drivers)")
            time.sleep(0.1)
        vc = ViewerClient(f"rerun+http://127.0.0.1:{port}/proxy")
        try:
            _shoot(vc, proc, load, png, tmp, expect, then, timeout)
        finally:
            _stop(proc)
        if not tmp.exists() or tmp.stat().st_size == 0:
            raise InputError("--screenshot: the viewer wrote no image")


def _shoot(vc: Any, proc: subprocess.Popen[bytes], load: Callable[[Any], None], png: Path, tmp: Path, expect: int,
           then: Callable[[Any], None] | None, timeout: float) -> None:
    try:
        load(vc)
        deadline = time.monotonic() + timeout
        while True:
            state = vc.get_state()
            if not state.loading and len(state.recordings) >= expect:
                break
            if time.monotonic() > deadline:
                raise InputError(f"--screenshot: the viewer was still loading after {timeout:.0f} s")
            time.sleep(0.2)
        if then is not None:
            then(vc)
            time.sleep(0.5)  # a frame for the change
        vc.save_screenshot(str(tmp))
    except ConnectionError as exc:  # the viewer listened, then died: no render context (no Vulkan driver)
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(timeout=5)
        if proc.poll() is not None:
            raise InputError(f"--screenshot {png}: the headless viewer exited before rendering (it needs Mesa's "
                             "software Vulkan: apt-get install mesa-vulkan-drivers)") from None
        raise InputError(f"--screenshot {png}: the headless viewer stopped answering ({exc})") from None


def stop_process(proc: subprocess.Popen[bytes]) -> None:
    _stop(proc)


def shutdown_server(server: Any, timeout: float = 5.0) -> None:
    """Stop a catalog server; its shutdown waits for connected viewers (a browser keeps its stream
    open), so after ``timeout`` this process exits without waiting for them."""
    import sys
    import threading

    done = threading.Thread(target=server.shutdown, daemon=True)
    done.start()
    done.join(timeout)
    if done.is_alive():
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(0)
