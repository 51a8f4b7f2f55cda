"""The meshcat viewer and `wgp view`: headless `--html` export of a candidate with its grasp pool, template
path and an exec-sim trajectory animation; the server on 127.0.0.1 only; no server process left behind;
a bad candidate id is one line and exit code 2.

The dataset is labelled by the stand-in labeller of `test_pipeline` (fast, the real schema); the
trajectory is written by the real exec-sim writers (`trajectory_table`, `RunDir`)."""

import base64
import os
import re
import subprocess
import sys
from pathlib import Path
from urllib.parse import urlparse

import numpy as np
import pyarrow as pa
import pytest
import umsgpack

from present.server import LOCALHOST, LocalMeshcat
from present.viewer import READY_Q, build_view, link_poses, load_candidate, read_trajectory
from wgp.runs import EXEC_MANIFEST
from sims.exec_sim import trajectory_table
from wgp.runs import RunDir
from wgp.config import load_run_config
from wgp.errors import InputError
from wgp.pipeline import run_label
from wgp.robot import load_robot

TESTS = Path(__file__).resolve().parent
REPO = TESTS.parent
TINY_TOML = """
shard_candidates = 60
[episodes]
pedestals = [0, 11, 25]
spin_count = 1
max_grasps = 6
[pairing]
pairs_per_pick = 4
reuse_cap = 6
"""
T_STEPS = 40
_BLOB = re.compile(r'fetch\("data:application/octet-binary;base64,([A-Za-z0-9+/=]+)"\)')


def _commands(html: str) -> list[dict]:
    """The meshcat commands embedded in a static HTML export."""
    return [umsgpack.unpackb(base64.b64decode(b)) for b in _BLOB.findall(html)]


def _camera(cmds: list[dict]) -> tuple[np.ndarray, np.ndarray]:
    """(orbit target, eye) (3,) m, world frame, of an export: meshcat 0.3.2 orbits about the scene's origin, so the
    target is minus the translation of the drawing ``/meshcat``; the eye is the Y-up camera position from there."""
    shift = [c for c in cmds if c["type"] == "set_transform" and c["path"] == "/meshcat"]
    pos = [c for c in cmds if c["type"] == "set_property" and c["path"] == "/Cameras/default/rotated/<object>"
           and c["property"] == "position"]
    assert len(shift) == 1 and len(pos) == 1, (shift, pos)
    target = -np.asarray(shift[0]["matrix"], np.float64).reshape(4, 4)[3, :3]  # column-major: translation last
    x, y, z = pos[0]["value"]
    return target, target + np.array([x, -z, y])


def _legend(cmds: list[dict]) -> tuple[str, tuple[int, int]]:
    """(the text, the (width, height) px) of the legend card that an export fixes to its camera."""
    import io

    from PIL import Image

    card = [c for c in cmds if c["type"] == "set_object" and c["path"] == "/Cameras/default/rotated/<object>/legend"]
    assert len(card) == 1, "no legend on the camera"
    url = card[0]["object"]["images"][0]["url"]
    assert url.startswith("data:image/png;base64,")
    png = Image.open(io.BytesIO(base64.b64decode(url.split(",", 1)[1])))
    return png.info["Description"], png.size


def _pixels(points, target, eye, window=(1200, 800), fov_y=75.0) -> np.ndarray:
    """(N, 2) pixel positions of world `points` (N, 3) seen by meshcat's default camera (vertical field of view
    `fov_y` deg, up = world +Z) at `eye` looking at `target`, in a `window` (width, height) px."""
    f = (target - eye) / np.linalg.norm(target - eye)
    right = np.cross(f, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, f)
    d = np.asarray(points, np.float64) - eye
    depth, t = d @ f, np.tan(np.radians(fov_y) / 2)
    assert np.all(depth > 0), "a point behind the camera"
    w, h = window
    return np.stack([w / 2 * (1 + (d @ right) / (depth * t * w / h)), h / 2 * (1 - (d @ up) / (depth * t))], axis=1)


def _server_pids() -> set[int]:
    """Live processes running a meshcat server (ours or meshcat's own)."""
    pids = set()
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                args = (d / "cmdline").read_bytes().decode("utf-8", "replace").split("\0")
            except OSError:
                continue
            if any(a.endswith("meshcat-server") or a == "meshcat.servers.zmqserver" for a in args):
                pids.add(int(d.name))
    return pids - {os.getpid()}


@pytest.fixture(autouse=True)
def no_stray_servers():
    before = _server_pids()
    yield
    left = _server_pids() - before
    assert not left, f"meshcat server processes left behind: {sorted(left)}"


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """(dataset dir, a candidate id with a failing segment, exec-sim dir holding that candidate's trajectory)."""
    root = tmp_path_factory.mktemp("view")
    (root / "tiny.toml").write_text(TINY_TOML)
    data = root / "data"
    run_label(load_run_config(root / "tiny.toml"), data, labeller="test_pipeline")
    from wgp.dataset import open_dataset

    cols = open_dataset(data).to_numpy(["candidate_id", "fail_segment", "T_W_Oi", "T_W_Of"])
    cid = int(cols["candidate_id"][np.flatnonzero(cols["fail_segment"] == 4)[0]])
    row = int(np.flatnonzero(cols["candidate_id"] == cid)[0])
    s = np.linspace(0.0, 1.0, T_STEPS)[:, None]
    q = np.hstack([READY_Q + 0.3 * s * np.sin(np.arange(7) + 1.0), np.full((T_STEPS, 2), 0.04) - 0.03 * s])
    obj = np.repeat(cols["T_W_Oi"][row : row + 1].astype(np.float64), T_STEPS, axis=0)
    obj[:, :3] += s * (cols["T_W_Of"][row, :3] - cols["T_W_Oi"][row, :3])
    traj = {"phase": np.zeros(T_STEPS, np.int8), "q": q.astype(np.float32), "q_target": q.astype(np.float32),
            "object_pose": obj.astype(np.float32), "contacts": np.zeros(T_STEPS, np.int8)}
    exec_dir = root / "exec"
    run = RunDir(exec_dir, EXEC_MANIFEST, "wgp-exec-sim", {"shard_rows": [1]}, {"data": str(data)})
    run.prepare(False)
    run.done[0] = run.write_shard(0, pa.table({"candidate_id": pa.array([cid], pa.int64()), "success": [True]}),
                                  {"trajectories": trajectory_table([cid], 50.0, [traj])})
    run.write_manifest()
    return data, cid, exec_dir, q


def _cli(*args, timeout=300) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS), str(REPO), os.environ.get("PYTHONPATH", "")])}
    wgp = Path(sys.executable).with_name("wgp")
    cmd = [str(wgp)] if wgp.is_file() else [sys.executable, "-m", "cli.main"]
    return subprocess.run([*cmd, "view", *args], cwd=REPO, env=env, capture_output=True, text=True, timeout=timeout)


def test_server_binds_localhost_only_and_is_reaped():
    with LocalMeshcat() as server:
        assert urlparse(server.zmq_url).hostname == LOCALHOST
        assert urlparse(server.web_url).hostname == LOCALHOST
        assert server.vis.url() == server.web_url
        pid = server.process.pid
        assert pid in _server_pids()
        ports = {urlparse(server.zmq_url).port, urlparse(server.web_url).port}
        listening = {}
        for table in ("/proc/net/tcp", "/proc/net/tcp6"):
            for line in Path(table).read_text().splitlines()[1:]:
                local, state = line.split()[1], line.split()[3]
                addr, port = local.rsplit(":", 1)
                if state == "0A" and int(port, 16) in ports:  # LISTEN
                    listening.setdefault(int(port, 16), set()).add(addr)
        assert set(listening) == ports, listening
        assert all(addrs == {"0100007F"} for addrs in listening.values()), listening  # 127.0.0.1, not 0.0.0.0 or ::
    assert server.process.poll() is not None and not Path(f"/proc/{pid}").exists()
    server.close()  # idempotent


def test_server_exits_when_its_parent_is_killed():
    import signal
    import time

    code = "from present.server import LocalMeshcat; s = LocalMeshcat(); print(s.process.pid, flush=True); import time; time.sleep(60)"
    p = subprocess.Popen([sys.executable, "-c", code], cwd=REPO, stdout=subprocess.PIPE, text=True)
    pid = int(p.stdout.readline())
    assert pid in _server_pids()
    p.send_signal(signal.SIGKILL)
    p.wait()
    deadline = time.monotonic() + 10
    while pid in _server_pids() and time.monotonic() < deadline:
        time.sleep(0.1)
    assert pid not in _server_pids()


def test_finger_links_follow_the_recorded_openings():
    robot = load_robot()
    q = np.r_[READY_Q, 0.01, 0.03][None]
    names, M = link_poses(robot, q)
    _, M_open = link_poses(robot, READY_Q[None])  # fingers fully open: 0.04 each
    hand = M[0, names.index("panda_hand")]
    for link, travel in (("panda_leftfinger", 0.01), ("panda_rightfinger", 0.03)):
        joint = next(j for j in robot.joints if j.child == link)
        local = np.linalg.inv(hand) @ M[0, names.index(link)]
        local_open = np.linalg.inv(hand) @ M_open[0, names.index(link)]
        np.testing.assert_allclose(local[:3, 3] - local_open[:3, 3], (travel - 0.04) * joint.axis, atol=1e-6,
                                   err_msg=link)
    np.testing.assert_allclose(M[0, names.index("panda_hand")], M_open[0, names.index("panda_hand")], atol=1e-6)


def test_html_export_of_candidate_grasps_path_and_trajectory(tiny, tmp_path):
    data, cid, exec_dir, q = tiny
    with LocalMeshcat() as server:
        s = build_view(server.vis, data=data, candidate_id=cid, exec_dir=exec_dir)
        out = server.write_html(tmp_path / "view.html")
    html = out.read_text()
    assert html.lstrip().startswith("<!DOCTYPE html>") and "MeshCat.Viewer" in html
    cmds = _commands(html)
    paths = {c["path"] for c in cmds if c["type"] == "set_object"}
    robot = load_robot()
    assert {f"/meshcat/robot/{link}" for link in robot.collision_meshes} <= paths
    assert {"/meshcat/object", "/meshcat/target", "/meshcat/template/path", "/meshcat/template/first_fail"} <= paths
    assert sum(p.startswith("/meshcat/scene/box_") for p in paths) >= 4  # 3 pedestals + the table
    grasp_markers = {p.split("/")[3] for p in paths if p.startswith("/meshcat/grasps/")}
    assert s["colored_by"] == "label" and len(grasp_markers) == s["grasps"] > 0 and s["top"] == []
    assert s["fail_sample"] is not None and s["frames"] == T_STEPS and s["candidate_id"] == cid
    text, _ = _legend(cmds)  # the label colours, with how many grasps have each
    counts = [int(m) for m in re.findall(r"^grasp: .*\((\d+)\)$", text, re.M)]
    assert sum(counts) == s["grasps"] and "object at pick" in text and "first failing segment" in text, text
    target = next(c for c in cmds if c["type"] == "set_object" and c["path"] == "/meshcat/target")
    assert target["object"]["materials"][0]["transparent"] and target["object"]["materials"][0]["color"] == 0x22CC44
    anims = [c for c in cmds if c["type"] == "set_animation"]
    assert len(anims) == 1
    clips = {a["path"]: a["clip"] for a in anims[0]["animations"]}
    assert "/meshcat/object" in clips and "/meshcat/robot/panda_leftfinger" in clips
    assert clips["/meshcat/object"]["fps"] == 50.0
    track = {t["name"]: t for t in clips["/meshcat/robot/panda_hand"]["tracks"]}[".position"]
    assert len(track["keys"]) == T_STEPS
    names, M = link_poses(robot, q)
    np.testing.assert_allclose([k["value"] for k in track["keys"]], M[:, names.index("panda_hand"), :3, 3], atol=1e-5)


def test_html_export_scored_by_a_model(tiny, tmp_path):
    """A checkpoint colours the pool by score and highlights the top 3 (a tiny model trained on the tiny data)."""
    from wgp.train import TrainConfig, train_model

    data, cid, _, _ = tiny
    run = tmp_path / "model"
    train_model(data, run, TrainConfig(max_epochs=1, warmup_epochs=1, batch_size=64))
    with LocalMeshcat() as server:
        s = build_view(server.vis, data=data, candidate_id=cid, ckpt=run)
        html = server.write_html(tmp_path / "scored.html").read_text()
    assert s["colored_by"] == "score" and len(s["top"]) == 3 and s["frames"] == 0
    cmds = _commands(html)
    assert not any(c["type"] == "set_animation" for c in cmds)
    top = next(c for c in cmds if c["type"] == "set_object" and c["path"] == f"/meshcat/grasps/{s['top'][0]}/palm")
    assert top["object"]["materials"][0]["opacity"] == 1.0
    from wgp.grasps import generate_grasps  # the legend: the score colours and this pool's range, scored here again
    from wgp.ranking import surviving_pool
    from wgp.scene import build_scene
    from wgp.train import load_model, score_pool

    cand = load_candidate(data, cid)
    grasps = generate_grasps(cand.run_config.grasps, build_scene(cand.run_config.scene).cuboid_size)
    scores = score_pool(*load_model(run), cand.T_W_Oi, cand.T_W_Of, grasps.take(surviving_pool(grasps.face, cand.support_face_i)))
    assert len(scores) == s["grasps"]
    np.testing.assert_allclose(s["score_range"], (scores.min(), scores.max()), atol=1e-6)
    text, (w, h) = _legend(cmds)
    assert "model score, red 0 → green 1" in text and f"{scores.min():.2f} – {scores.max():.2f}, {len(scores)} grasps" in text, text
    assert text.splitlines() == s["legend"] and w > 300 and h > 100


def test_the_view_frames_the_candidate_and_wide_frames_the_workspace(tiny, tmp_path):
    """The orbit target is inside the candidate's box (object at pick and place, template path); in a 1200 x 800
    frame the object at pick and every path sample are in view and the object spans a good part of it; `wide`
    backs off to the workspace (as the old view did: the object some 50 x 70 px)."""
    from wgp.scene import build_scene
    from wgp.template import template_path

    data, cid, _, _ = tiny
    cand = load_candidate(data, cid)
    scene = build_scene(cand.run_config.scene)
    obj = scene.corners(cand.T_W_Oi)
    path = template_path(cand.T_W_Oi, cand.T_W_Of, cand.T_Oi_G, cand.run_config.template, "full")
    box = np.vstack([obj, scene.corners(cand.T_W_Of), path.samples[: int(path.counts), :3]])
    spans = {}
    for wide in (False, True):
        with LocalMeshcat() as server:
            s = build_view(server.vis, data=data, candidate_id=cid, wide=wide)
            cmds = _commands(server.write_html(tmp_path / f"wide{wide}.html").read_text())
        target, eye = _camera(cmds)
        np.testing.assert_allclose([target, eye], [s["camera"]["target"], s["camera"]["eye"]], atol=1e-9)
        seen = _pixels(np.vstack([obj, box]), target, eye)
        assert np.all((seen >= 0) & (seen <= [1200, 800])), (wide, seen.min(0), seen.max(0))
        spans[wide] = np.ptp(_pixels(obj, target, eye), axis=0)
        if not wide:
            assert np.all((target >= box.min(0)) & (target <= box.max(0))), (target, box.min(0), box.max(0))
    assert spans[False][0] >= 0.1 * 1200 and spans[False][1] >= 0.18 * 800, spans  # tiny's candidate: ~136 x 174 px
    assert np.all(spans[True] < 0.6 * spans[False]), spans


def test_cli_html_export_headless(tiny, tmp_path):
    _, cid, exec_dir, _ = tiny
    out = tmp_path / "cli.html"
    r = _cli("--exec", str(exec_dir), "--html", str(out), "--no-open")  # the candidate and dataset come from the run
    assert r.returncode == 0, r.stderr
    assert f"candidate {cid}" in r.stdout and "trajectory of 40 samples" in r.stdout
    assert any(c["type"] == "set_animation" for c in _commands(out.read_text()))


def test_cli_serves_on_localhost_until_ctrl_c(tiny):
    """Without --html: prints the 127.0.0.1 URL, serves the viewer page, and on Ctrl-C exits 0 and kills the server."""
    import signal
    import time
    import urllib.request

    data, cid, _, _ = tiny
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS), str(REPO), os.environ.get("PYTHONPATH", "")])}
    wgp = Path(sys.executable).with_name("wgp")
    cmd = [str(wgp)] if wgp.is_file() else [sys.executable, "-m", "cli.main"]
    # Ctrl-C as in a terminal: SIGINT handled by default in `wgp view`, even where this test runs with it ignored (a
    # background job, `nohup pytest &`, hands SIG_IGN down to every child; an ignored SIGINT stays ignored in Python)
    p = subprocess.Popen([*cmd, "view", "--data", str(data), "--candidate", str(cid), "--no-open"], cwd=REPO, env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline, url = time.monotonic() + 120, None
        while url is None and time.monotonic() < deadline:
            line = p.stdout.readline()
            if not line:
                break
            if line.startswith("meshcat: "):
                url = line.split()[1]
        assert url is not None and urlparse(url).hostname == LOCALHOST, p.stderr.read() if p.poll() is not None else url
        with urllib.request.urlopen(url, timeout=10) as page:
            assert page.status == 200 and b"<html" in page.read().lower()
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=30)
        assert p.returncode == 0, err
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()


def test_cli_bad_input_is_one_line_exit_2(tiny, tmp_path):
    data, cid, exec_dir, _ = tiny
    out = tmp_path / "bad.html"
    cases = [(("--data", str(data), "--candidate", "999999"), "999999"),
             (("--exec", str(exec_dir), "--candidate", "999999"), "999999"),
             (("--data", str(data)), "--candidate"),
             (("--data", str(data), "--candidate", str(cid), "--ckpt", str(tmp_path / "no-run")), "not a trained run"),
             (("--exec", str(tmp_path)), "not a wgp exec-sim run")]
    for args, needle in cases:
        r = _cli(*args, "--html", str(out))
        assert r.returncode == 2, (args, r.stdout, r.stderr)
        assert needle in r.stderr and "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
        assert not out.exists()
    r = _cli("--data", str(data), "--candidate", str(cid), "--html", str(tmp_path / "no-dir" / "x.html"))
    assert r.returncode == 2 and "does not exist" in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_read_trajectory_errors(tiny, tmp_path):
    _, cid, exec_dir, _ = tiny
    assert read_trajectory(exec_dir).candidate_id == cid
    with pytest.raises(InputError, match="no trajectory"):
        read_trajectory(exec_dir, cid + 12345)
    with pytest.raises(Exception, match="not a wgp exec-sim run"):
        read_trajectory(tmp_path)
