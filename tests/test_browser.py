"""A real browser on the pages we export: headless Chromium loads the meshcat viewer's HTML and a report page.

It checks that
- the viewer's 3D canvas is not blank: a screenshot has pixel variance (a page without WebGL is one flat
  colour), and differs from the screenshot of an empty scene (background and grid only) over enough
  pixels that the scene's boxes, robot and grasp markers were drawn;
- a report's images load: every ``<img>`` is complete with a natural width > 0;
- neither page logs a JavaScript error.

How: each page is loaded by ``chromium --headless=new`` (WebGL through SwiftShader, so no GPU is needed),
once with ``--screenshot`` (the viewer) and once with ``--dump-dom`` on an instrumented copy: a script put
first in its ``<head>`` records uncaught errors, unhandled promise rejections and ``console.error`` calls,
and after the load event the state of every image, as data attributes of ``<html>``, which the dumped DOM
carries back. The console lines Chromium writes to stderr (``--enable-logging=stderr``) are scanned for
"Uncaught" as well. A deliberately broken page checks that these detectors do fire.

The report page is `present.report.build_report`'s on a small synthetic label dataset (a stand-in page with
two matplotlib PNGs where that module is absent); ``WGP_REPORT_HTML=/path/report.html`` checks any other
report. Chromium is the Debian package `chromium` (``.ci/run`` installs it), or the browser that
``WGP_CHROMIUM`` names; if it is missing, the test installs it with apt-get where it can (root, apt-get
present) and is skipped, saying why, only where it cannot.
"""

import html as html_lib
import json
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from present.server import BROWSERS, headless_chromium_command
WINDOW = (800, 600)
MIN_STD = 10.0  # screenshot pixel std (0..255): a blank page is ~0, the meshcat background gradient ~59
MIN_DRAWN = 0.005  # share of pixels that must differ from the empty scene's screenshot (the test scene: ~3 %)
_DIFF_LEVEL = 24  # a pixel differs when some channel differs by more than this (0..255)
_CHROMIUM_TIMEOUT = 120  # s per browser run

_PRELUDE = """<script>(function () {
  var root = document.documentElement, errors = [];
  function record(kind, msg) {
    errors.push(kind + ": " + String(msg));
    root.setAttribute("data-wgp-js-errors", JSON.stringify(errors));
  }
  root.setAttribute("data-wgp-js-errors", "[]");
  window.addEventListener("error", function (e) { record("uncaught", e.message); });
  window.addEventListener("unhandledrejection", function (e) {
    record("unhandled rejection", e.reason && e.reason.message ? e.reason.message : e.reason);
  });
  var consoleError = console.error;
  console.error = function () {
    record("console.error", Array.prototype.map.call(arguments, String).join(" "));
    return consoleError.apply(console, arguments);
  };
  window.addEventListener("load", function () {
    var imgs = Array.prototype.slice.call(document.images);
    imgs.forEach(function (img) { img.loading = "eager"; });
    Promise.all(imgs.map(function (img) {
      return img.complete ? null : new Promise(function (done) {
        img.addEventListener("load", done); img.addEventListener("error", done);
      });
    })).then(function () {
      var broken = imgs.filter(function (img) { return !(img.complete && img.naturalWidth > 0); })
                       .map(function (img) { return img.getAttribute("src").slice(0, 200); });
      root.setAttribute("data-wgp-images", JSON.stringify({total: imgs.length, broken: broken}));
    });
  });
})();</script>"""


# ---- the browser ---------------------------------------------------------------------------------

def _find_chromium() -> str | None:
    env = os.environ.get("WGP_CHROMIUM")
    if env:
        if not Path(env).is_file():
            pytest.fail(f"WGP_CHROMIUM={env} is not a file")
        return env
    return next((p for p in map(shutil.which, BROWSERS) if p), None)


def _install_chromium() -> str:
    """Try to install the Debian package; returns why it failed ('' on success)."""
    if shutil.which("apt-get") is None:
        return "apt-get is not available"
    if hasattr(os, "geteuid") and os.geteuid() != 0:
        return "not root, so apt-get cannot install it"
    env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
    why = ""
    for cmd in (["apt-get", "install", "-y", "-qq", "chromium"], ["apt-get", "update", "-qq"],
                ["apt-get", "install", "-y", "-qq", "chromium"]):
        try:
            r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=900, check=False)
        except subprocess.TimeoutExpired:
            return f"{' '.join(cmd)} timed out"
        if r.returncode == 0 and cmd[1] == "install":
            return ""
        why = f"{' '.join(cmd)} exited {r.returncode}: {(r.stderr or r.stdout).strip()[-300:]}"
    return why


@pytest.fixture(scope="module")
def chromium() -> str:
    path = _find_chromium()
    if path is None:
        why = _install_chromium()
        path = _find_chromium()
        if path is None:
            pytest.skip(f"headless Chromium is not installed ({', '.join(BROWSERS)} not on PATH) and could not be "
                        f"installed: {why or 'apt-get install chromium gave no chromium binary'}")
    return path


def _run(chromium: str, url: str, profile: Path, *args: str, budget_ms: int = 5000) -> subprocess.CompletedProcess:
    """One headless Chromium run on `url` (its own fresh profile); stdout is the --dump-dom output."""
    cmd = headless_chromium_command(chromium, url, profile, *args, window=WINDOW, budget_ms=budget_ms)
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=_CHROMIUM_TIMEOUT, stdin=subprocess.DEVNULL,
                       check=False)
    assert r.returncode == 0, f"chromium exited {r.returncode} on {url}:\n{r.stderr[-3000:]}"
    return r


def _uncaught(stderr: str) -> list[str]:
    """The page's uncaught errors among the console lines Chromium logged to stderr."""
    return [line for line in stderr.splitlines() if ":CONSOLE" in line and "Uncaught" in line]


def screenshot(chromium: str, page: Path, work: Path) -> tuple[np.ndarray, list[str]]:
    """((H, W, 3) uint8 RGB screenshot of `page`, its uncaught-error console lines)."""
    from PIL import Image

    png = work / f"{page.stem}.png"
    r = _run(chromium, page.resolve().as_uri(), work / f"profile-{page.stem}-shot", f"--screenshot={png}")
    assert png.is_file(), f"chromium wrote no screenshot of {page}:\n{r.stderr[-2000:]}"
    with Image.open(png) as im:
        return np.asarray(im.convert("RGB")), _uncaught(r.stderr)


def inspect_page(chromium: str, page: Path, work: Path) -> dict:
    """Load an instrumented copy of `page` (relative URLs still resolve against its folder) and return
    {"errors": JS errors recorded by the page and logged by Chromium, "images": {"total", "broken"} or None}."""
    text = page.read_text(encoding="utf-8")
    head = _PRELUDE if re.search(r"<base[\s>]", text, re.IGNORECASE) else f'<base href="{page.resolve().parent.as_uri()}/">{_PRELUDE}'
    m = re.search(r"<head[^>]*>", text, re.IGNORECASE) or re.search(r"<html[^>]*>", text, re.IGNORECASE)
    text = text[: m.end()] + head + text[m.end():] if m else head + text
    copy = work / f"{page.stem}.instrumented.html"
    copy.write_text(text, encoding="utf-8")
    r = _run(chromium, copy.as_uri(), work / f"profile-{page.stem}-dom", "--dump-dom")
    root = re.search(r"<html[^>]*>", r.stdout, re.IGNORECASE)
    assert root is not None, f"no DOM came back for {page}:\n{r.stderr[-2000:]}"
    attrs = {k: json.loads(html_lib.unescape(v)) for k, v in re.findall(r'(data-wgp-[a-z-]+)="([^"]*)"', root.group(0))}
    assert "data-wgp-js-errors" in attrs, f"the instrumentation did not run on {page}"
    return {"errors": attrs["data-wgp-js-errors"] + _uncaught(r.stderr), "images": attrs.get("data-wgp-images")}


# ---- the pages -----------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def viewer_pages(tmp_path_factory) -> tuple[Path, Path]:
    """(an exported view: the scene, the Panda, the cuboid, its target, a few scored grasps and a short animation;
    the same viewer with an empty scene), both written by `LocalMeshcat.write_html`."""
    from present.server import LocalMeshcat
    from present.viewer import READY_Q, animate_trajectory, draw_grasps, draw_object, draw_robot, draw_scene
    from wgp.grasps import generate_grasps
    from wgp.robot import load_robot
    from wgp.scene import build_scene

    out = tmp_path_factory.mktemp("viewer")
    scene, robot = build_scene(), load_robot()
    grasps = generate_grasps(cuboid_size=scene.cuboid_size)
    grasps = grasps.take(np.flatnonzero(grasps.face < 4)[::12])  # a few side grasps
    T_W_Oi, T_W_Of = scene.object_pose(16, 1, 0.3), scene.object_pose(11, 1, 0.3)
    s = np.linspace(0.0, 1.0, 20)[:, None]
    q = np.hstack([READY_Q + 0.3 * s * np.sin(np.arange(7) + 1.0), np.full((20, 2), 0.04)])
    obj = np.repeat(T_W_Oi[None], 20, axis=0)
    obj[:, :3] += s * (T_W_Of[:3] - T_W_Oi[:3])
    with LocalMeshcat() as server:
        vis = server.vis
        vis.delete()
        empty = server.write_html(out / "empty.html")
        draw_scene(vis, scene)
        draw_robot(vis, robot, READY_Q)
        draw_object(vis, "object", scene.cuboid_size, T_W_Oi)
        draw_object(vis, "target", scene.cuboid_size, T_W_Of, color=0x22CC44, opacity=0.35)
        draw_grasps(vis, T_W_Oi, grasps, scores=np.linspace(0.0, 1.0, len(grasps)))
        animate_trajectory(vis, robot, q, obj, 50.0, play=False)
        view = server.write_html(out / "view.html")
    return view, empty


def _stand_in_report(out: Path) -> Path:
    """A report-like page: a title, two matplotlib PNGs beside it (relative src) and a caption each."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    figs = []
    for name, fn in (("rates", np.sin), ("errors", np.cos)):
        fig, ax = plt.subplots(figsize=(4, 3), dpi=80)
        x = np.linspace(0, 6, 50)
        ax.plot(x, fn(x))
        ax.set(title=name, xlabel="x (m)", ylabel="y (1)")
        fig.savefig(out / f"{name}.png")
        plt.close(fig)
        figs.append(name)
    body = "".join(f'<figure><img src="{n}.png" alt="{n}"><figcaption>{n}</figcaption></figure>' for n in figs)
    page = out / "report.html"
    page.write_text(f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>report</title></head>"
                    f"<body><h1>report</h1>{body}</body></html>", encoding="utf-8")
    return page


@pytest.fixture(scope="module")
def report_page(tmp_path_factory) -> Path:
    """WGP_REPORT_HTML if set; else `present.report.build_report` on a small synthetic label dataset (its heat maps);
    else, without that module, the stand-in page."""
    env = os.environ.get("WGP_REPORT_HTML")
    if env:
        return Path(env)
    out = tmp_path_factory.mktemp("report")
    try:
        from present.report import build_report
    except ModuleNotFoundError as e:
        if e.name != "present.report":
            raise
        return _stand_in_report(out)
    from test_train import synthetic_dataset

    synthetic_dataset(out / "data", n=600, unknown_col=0.1)
    report = build_report(data=out / "data", out=out / "report")
    assert report["figures"], report
    return report["html"]


# ---- the checks ----------------------------------------------------------------------------------

def test_viewer_canvas_is_not_blank(chromium, viewer_pages, tmp_path):
    view, empty = viewer_pages
    shot, uncaught = screenshot(chromium, view, tmp_path)
    blank, _ = screenshot(chromium, empty, tmp_path)
    assert shot.shape == blank.shape == (WINDOW[1], WINDOW[0], 3), (shot.shape, blank.shape)
    assert shot.std() > MIN_STD, f"the viewer's screenshot is blank (pixel std {shot.std():.1f}): no WebGL?"
    drawn = (np.abs(shot.astype(np.int16) - blank.astype(np.int16)).max(axis=-1) > _DIFF_LEVEL).mean()
    assert drawn > MIN_DRAWN, f"only {drawn:.2%} of the pixels differ from an empty scene: nothing was drawn"
    assert not uncaught, uncaught


def test_viewer_logs_no_javascript_errors(chromium, viewer_pages, tmp_path):
    view, _ = viewer_pages
    found = inspect_page(chromium, view, tmp_path)
    assert found["errors"] == [], found["errors"]


def test_report_images_load_without_javascript_errors(chromium, report_page, tmp_path):
    found = inspect_page(chromium, report_page, tmp_path)
    images = found["images"]
    assert images is not None, f"{report_page} did not finish loading"
    assert images["total"] >= 1, f"{report_page} has no <img>"
    assert images["broken"] == [], f"images that did not load in {report_page}: {images['broken']}"
    assert found["errors"] == [], found["errors"]


def test_the_detectors_fire_on_a_broken_page(chromium, tmp_path):
    """A page with a missing image, a console.error, an uncaught exception and a rejected promise is caught."""
    page = tmp_path / "broken.html"
    page.write_text("<!DOCTYPE html><html><head><title>broken</title></head><body>"
                    '<img src="missing.png"><img src="data:image/png;base64,iVBORw0KGgo=">'
                    "<script>console.error('boom'); Promise.reject(new Error('nope')); undefinedFunction();</script>"
                    "</body></html>", encoding="utf-8")
    found = inspect_page(chromium, page, tmp_path)
    assert found["images"] == {"total": 2, "broken": ["missing.png", "data:image/png;base64,iVBORw0KGgo="]}, found
    text = "\n".join(found["errors"])
    for needle in ("console.error: boom", "unhandled rejection: nope", "uncaught: Uncaught ReferenceError"):
        assert needle in text, (needle, found["errors"])
    assert any(":CONSOLE" in e and "Uncaught ReferenceError" in e for e in found["errors"]), found["errors"]
    shot, uncaught = screenshot(chromium, page, tmp_path)
    assert uncaught and shot.std() < MIN_STD  # a white page with two broken-image icons
