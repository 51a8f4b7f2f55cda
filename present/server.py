"""A meshcat server on 127.0.0.1, its self-contained HTML export, and screenshots in headless Chromium.

meshcat 0.3.2's own `meshcat-server` binds its ZMQ socket to 127.0.0.1 but its HTTP / WebSocket server to
every interface, and `Visualizer.close()` is broken. `LocalMeshcat` runs the same bridge
(`meshcat.servers.zmqserver.ZMQWebSocketBridge`) in a subprocess of its own (``python -m present.server
--meshcat-server``) with both sockets bound to `LOCALHOST`, in a new process group that `close()` (or
leaving the `with` block, or interpreter exit) terminates and reaps; a server whose parent dies without
closing it (SIGKILL) exits by itself within a second. `write_html` asks that server for `static_html()`,
which needs no browser; `screenshot_html` renders such a file in headless Chromium (WebGL through
SwiftShader, no GPU needed). What is drawn is `present.viewer`.
"""

import atexit
import os
import queue
import signal
import subprocess
import sys
import threading
from pathlib import Path

from wgp.errors import InputError, WgpError
from wgp.runs import atomic_file

__all__ = ["LOCALHOST", "BROWSERS", "ViewerError", "LocalMeshcat", "check_html_path", "headless_chromium_command",
           "screenshot_html"]

LOCALHOST = "127.0.0.1"
_SERVER_FLAG = "--meshcat-server"
_REPO = Path(__file__).resolve().parent.parent


class ViewerError(WgpError):
    """The meshcat server could not be started or did not answer."""


def _serve() -> None:
    """The server subprocess: meshcat's ZMQ/WebSocket bridge with its HTTP server on LOCALHOST too."""
    from meshcat.servers.zmqserver import ZMQWebSocketBridge

    class _LocalBridge(ZMQWebSocketBridge):
        def make_app(self):
            app = super().make_app()
            listen = app.listen
            app.listen = lambda port, **kw: listen(port, address=LOCALHOST, **kw)  # meshcat passes no address (= all)
            return app

    import tornado.ioloop

    bridge = _LocalBridge(host=LOCALHOST)
    parent = os.getppid()

    def orphaned():  # the parent was killed before it could stop us (SIGKILL, SIGTERM): exit too
        if os.getppid() != parent:
            bridge.ioloop.stop()

    tornado.ioloop.PeriodicCallback(orphaned, 500).start()
    print(f"zmq_url={bridge.zmq_url}", flush=True)
    print(f"web_url={bridge.web_url}", flush=True)
    try:
        bridge.run()
    except KeyboardInterrupt:
        pass


BROWSERS = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
"""Headless browsers `headless_chromium` looks for on PATH (Debian's `chromium` package: /usr/bin/chromium)."""


def headless_chromium_command(chromium: str, url: str, profile: Path, *args: str, window=(1200, 800),
                              budget_ms: int = 5000) -> list[str]:
    """The command line of one headless Chromium run on `url`: WebGL through SwiftShader (no GPU needed), a fresh
    profile, `budget_ms` of virtual time for the page to render, console messages on stderr."""
    return [chromium, "--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--no-first-run",
            "--disable-extensions", "--enable-unsafe-swiftshader", "--use-angle=swiftshader", "--hide-scrollbars",
            f"--user-data-dir={profile}", f"--window-size={window[0]},{window[1]}", f"--virtual-time-budget={budget_ms}",
            "--enable-logging=stderr", "--v=0", *args, url]


def screenshot_html(html, png, *, window=(1200, 800), budget_ms: int = 8000) -> Path:
    """Render the HTML file `html` in headless Chromium and write its screenshot to `png`; returns `png`."""
    import shutil
    import tempfile

    chromium = next((p for p in map(shutil.which, BROWSERS) if p), None)
    if chromium is None:
        raise ViewerError(f"--screenshot needs headless Chromium ({', '.join(BROWSERS)} on PATH); "
                          "install the Debian package: apt-get install chromium")
    png = Path(png)
    if not png.parent.is_dir():
        raise ViewerError(f"--screenshot {png}: the folder {png.parent} does not exist")
    with tempfile.TemporaryDirectory() as tmp:
        shot = Path(tmp) / "shot.png"
        cmd = headless_chromium_command(chromium, Path(html).resolve().as_uri(), Path(tmp) / "profile",
                                        f"--screenshot={shot}", window=window, budget_ms=budget_ms)
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=120, stdin=subprocess.DEVNULL, check=False)
        if r.returncode != 0 or not shot.is_file():
            raise ViewerError(f"chromium could not render {html} (exit code {r.returncode})")
        shutil.copyfile(shot, png)
    return png


def check_html_path(path, *, option: str = "--html", suffixes=(".html", ".htm")) -> Path:
    """`path` as a Path if a file of one of `suffixes` can be written there for `option` (InputError otherwise)."""
    path = Path(path)
    if path.is_dir():
        raise InputError(f"{option} {path} is a directory")
    if not path.parent.is_dir():
        raise InputError(f"{option} {path}: folder {path.parent} does not exist")
    if path.suffix.lower() not in suffixes:
        raise InputError(f"{option} {path} must end in {' or '.join(suffixes)}")
    return path


class LocalMeshcat:
    """A meshcat server bound to 127.0.0.1 in its own process group, and a `meshcat.Visualizer` on it.

    Attributes:
        vis: the `meshcat.Visualizer`.
        zmq_url, web_url: where the server listens (both on `LOCALHOST`).
        process: the server's `subprocess.Popen`.
    """

    def __init__(self, *, timeout: float = 30.0):
        import warnings

        import zmq

        with warnings.catch_warnings():  # meshcat 0.3.2 imports the deprecated zmq.eventloop.ioloop
            warnings.simplefilter("ignore", DeprecationWarning)
            from meshcat.visualizer import ViewerWindow, Visualizer

        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(p for p in (str(_REPO), env.get("PYTHONPATH", "")) if p)
        self.process = subprocess.Popen([sys.executable, "-u", "-m", "present.server", _SERVER_FLAG], stdin=subprocess.DEVNULL,
                                        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, env=env, start_new_session=True)
        atexit.register(self.close)
        lines: queue.Queue = queue.Queue()

        def drain(stream):  # keep reading so the server never blocks on a full pipe
            for raw in stream:
                lines.put(raw.decode("utf-8", "replace").strip())
            lines.put(None)

        self._drain = threading.Thread(target=drain, args=(self.process.stdout,), daemon=True)
        self._drain.start()
        urls = {}
        try:
            while len(urls) < 2:
                line = lines.get(timeout=timeout)
                if line is None:
                    raise ViewerError(f"the meshcat server exited at start with code {self.process.wait()}")
                key, _, value = line.partition("=")
                if key in ("zmq_url", "web_url"):
                    urls[key] = value
        except queue.Empty:
            self.close()
            raise ViewerError(f"the meshcat server did not start within {timeout:g} s") from None
        except BaseException:
            self.close()
            raise
        self.zmq_url, self.web_url = urls["zmq_url"], urls["web_url"]
        window = ViewerWindow.__new__(ViewerWindow)  # not ViewerWindow(...): it would start meshcat's own server or print
        window.server_proc, window.zmq_url, window.web_url = self.process, self.zmq_url, self.web_url
        window.connect_zmq()
        window.zmq_socket.setsockopt(zmq.LINGER, 0)
        window.zmq_socket.setsockopt(zmq.RCVTIMEO, int(1000 * max(timeout, 60.0)))  # a dead server raises, not hangs
        self._window = window
        self.vis = Visualizer(window=window)

    def write_html(self, path) -> Path:
        """Write the scene (animations included) as one self-contained HTML file, atomically; returns the path."""
        path = check_html_path(path)
        html = self.vis.static_html()
        with atomic_file(path) as tmp:
            tmp.write_text(html, encoding="utf-8")
        return path

    def publish(self, html=None, *, hint: str = "Ctrl-C to stop") -> None:
        """Write the view to the HTML file `html` and say so, or, without one, print the URL (with `hint`) and serve
        until the server stops or Ctrl-C: how the examples end."""
        if html is not None:
            print(f"wrote {self.write_html(html)}")
            return
        print(f"meshcat: {self.web_url}  ({hint})")
        try:
            self.process.wait()
        except KeyboardInterrupt:
            pass

    def close(self) -> None:
        """Terminate the server's process group and reap it (idempotent)."""
        window = getattr(self, "_window", None)
        if window is not None:
            window.zmq_socket.close(linger=0)
            self._window = None
        proc = self.process
        if proc.poll() is None:
            try:
                os.killpg(proc.pid, signal.SIGTERM)
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
            except ProcessLookupError:
                pass
        proc.wait()
        self._drain.join(timeout=2)  # EOF once the server is gone
        if proc.stdout is not None and not self._drain.is_alive():
            proc.stdout.close()
        atexit.unregister(self.close)

    def __enter__(self) -> "LocalMeshcat":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


if __name__ == "__main__" and sys.argv[1:] == [_SERVER_FLAG]:
    _serve()
