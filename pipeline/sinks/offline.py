"""Keep the web viewer's page on this machine: a same-origin proxy that adds a Content-Security-Policy.

The Rerun web viewer (the ``rerun --serve-web`` binary of rerun-sdk 0.41) serves a page that, by
itself, reaches out to Rerun's analytics host (tel.rerun.io), app.rerun.io, api.github.com (a
version check) and Google's font service; none of it can be switched off from the command line.
The project serves the page through this proxy instead: every response gets a CSP that lets the
page talk only to its own origin and to the viewer's gRPC address, so the browser itself refuses
every other request (the page falls back to its bundled fonts). Tested in headless Chromium.
"""

from __future__ import annotations

import http.client
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from urllib.parse import urlsplit

_HOP = {"connection", "keep-alive", "proxy-authenticate", "proxy-authorization", "te", "trailers",
        "transfer-encoding", "upgrade", "content-security-policy"}


def content_security_policy(grpc_url: str) -> str:
    """Only this origin and the viewer's gRPC server (``rerun+http://HOST:PORT/proxy``)."""
    netloc = urlsplit(grpc_url.replace("rerun+", "", 1)).netloc
    grpc = f"http://{netloc} ws://{netloc}"
    return ("default-src 'self' blob: data:; "
            "script-src 'self' 'unsafe-inline' 'unsafe-eval' 'wasm-unsafe-eval' blob:; "
            "style-src 'self' 'unsafe-inline'; font-src 'self' data:; img-src 'self' data: blob:; "
            f"connect-src 'self' blob: data: {grpc}; worker-src 'self' blob:")


def start_offline_proxy(upstream_port: int, bind: str, port: int, grpc_url: str) -> ThreadingHTTPServer:
    """Serve ``http://127.0.0.1:upstream_port`` on ``bind:port`` with the CSP; returns the server
    (running in a daemon thread; ``shutdown()`` stops it)."""
    csp = content_security_policy(grpc_url)

    class Handler(BaseHTTPRequestHandler):
        protocol_version = "HTTP/1.1"

        def _forward(self, body: bool) -> None:
            conn = http.client.HTTPConnection("127.0.0.1", upstream_port, timeout=60)
            try:
                length = int(self.headers.get("Content-Length") or 0)
                data = self.rfile.read(length) if length else None
                headers = {k: v for k, v in self.headers.items() if k.lower() not in _HOP and k.lower() != "host"}
                conn.request(self.command, self.path, body=data, headers=headers)
                resp = conn.getresponse()
                payload = resp.read()
                self.send_response(resp.status, resp.reason)
                for k, v in resp.getheaders():
                    if k.lower() not in _HOP and k.lower() != "content-length":
                        self.send_header(k, v)
                self.send_header("Content-Security-Policy", csp)
                self.send_header("Content-Length", str(len(payload)))
                self.end_headers()
                if body:
                    self.wfile.write(payload)
            except OSError:
                self.send_error(502, "the Rerun web viewer did not answer")
            finally:
                conn.close()

        def do_GET(self) -> None:  # noqa: N802 - http.server's naming
            self._forward(True)

        def do_HEAD(self) -> None:  # noqa: N802
            self._forward(False)

        def do_POST(self) -> None:  # noqa: N802
            self._forward(True)

        def log_message(self, format: str, *args: object) -> None:  # noqa: A002 - quiet
            pass

    server = ThreadingHTTPServer((bind, port), Handler)
    server.daemon_threads = True
    threading.Thread(target=server.serve_forever, name="web-viewer-proxy", daemon=True).start()
    return server
