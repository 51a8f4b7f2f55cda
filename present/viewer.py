"""Meshcat views of a candidate: the scene, the Panda posed by our FK, grasp markers, the template path,
and playback of an executed trajectory (`wgp view`).

    inputs = load_view(data="runs/quick", candidate_id=17, exec_dir="runs/exec", ckpt="runs/main")  # checked first
    with LocalMeshcat() as server:                       # present.server: a meshcat server on 127.0.0.1 only
        summary = draw_view(server.vis, inputs)
        server.write_html("view.html")                   # one self-contained file, animation included

The meshcat server, its HTML export and the headless-Chromium screenshot are `present.server`.

**What is drawn** (meshcat paths under ``/meshcat``):

- ``scene/box_<k>``: the pedestals and the table slab (`Scene.environment_boxes`);
- ``robot/<link>``: the URDF collision meshes (`Robot.collision_meshes`) posed by `warp_kernels.eval_fk`;
- ``object``: the cuboid at ᵂT_Oi; ``target``: a green translucent ghost at ᵂT_Of;
- ``grasps/<grasp_id>``: a small U-shaped gripper marker at ᵂT_G = ᵂT_Oi ∘ ᴼT_G for every grasp of the
  surviving pool (`wgp.ranking.surviving_pool`), coloured by model score (red 0 → green 1) when a
  checkpoint is given, else by the stored labels of that pick/place (green feasible, red no IK, orange
  collision, grey not labelled); the top 3 by score are drawn larger and opaque;
- ``template/path``: the candidate's P(i)→G(i)→L(i)→L(f)→P(f)→G(f) TCP samples (`wgp.template.template_path`),
  the first failing segment (`fail_segment`) in red and a red sphere at its first sample;
- an `Animation` of an exec-sim trajectory (`OUT/trajectories/shard-*.parquet`): every link (fingers at
  their recorded openings) and the object, at the recorded rate.

**Camera and legend.** `draw_view` frames the candidate (the object at pick and place, its grasp markers,
the template path, the executed object poses) from the front-right above; ``wide=True`` (`wgp view --wide`)
frames the pedestals, the table and the robot instead. meshcat 0.3.2 always orbits about its scene's origin,
so `frame_camera` moves the drawing ``/meshcat`` to put the framed centre there (and hides the axes, which
would mark that centre, not the world's). `draw_legend` keys the colours (the score scale with the pool's
range boxed, or the label counts; object, target, path, failing segment) on a card that is a child of the
camera, ``/Cameras/default/rotated/<object>/legend``: it stays at the frame's top left as the view moves,
in the live viewer, the HTML export and the screenshot alike.
"""

import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from wgp.dataset import POSE_COLUMNS
from wgp.runs import EXEC_FORMAT, EXEC_MANIFEST, read_run_manifest
from wgp.errors import DatasetError, InputError

__all__ = ["frame_camera", "draw_legend", "READY_Q", "Candidate", "Trajectory", "load_candidate",
           "read_trajectory", "link_poses", "draw_scene", "draw_robot", "draw_object", "draw_grasps",
           "draw_template_path", "animate_trajectory", "ViewInputs", "load_view", "draw_view", "build_view"]

READY_Q = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])
"""(7,) rad: the arm pose drawn when nothing else gives one (the Franka 'ready' pose)."""

_LEGEND_PATH = "/Cameras/default/rotated/<object>/legend"  # a child of the camera: it moves with the view
_MAX_FRAMES = 2000  # animation keyframes at most; longer trajectories are strided

_ROBOT_COLOR, _OBJECT_COLOR, _TARGET_COLOR = 0xD8D8D8, 0xE08A2E, 0x22CC44
_PEDESTAL_COLOR, _TABLE_COLOR, _PATH_COLOR, _FAIL_COLOR = 0xA89F8C, 0x6E6E6E, 0x2F6FE0, 0xE02020
_LABEL_COLORS = {"feasible": 0x2CA02C, "no_ik": 0xD62728, "collision": 0xFF8C1A, "unknown": 0x9A9A9A}
_LABEL_NAMES = {"feasible": "feasible (IK and collision-free)", "no_ik": "no IK", "collision": "collision",
                "unknown": "not labelled"}
_MARKER_DEPTH, _MARKER_STEM = 0.05, 0.04  # m: a full-size gripper marker's fingers and stem (TCP to stem end: 9 cm)

_VIEW_FROM = np.array([1.1, -0.9, 0.8])  # the camera's direction from what it frames (front-right, above), world frame
_FOV_Y = 75.0  # deg: the vertical field of view of meshcat's default camera
_FILL = 0.9  # share of the frame that the framed box may fill
_MIN_ASPECT = 4 / 3  # frame width / height that framing and the legend allow for (the screenshot's 1200 x 800 is 1.5)

_LEGEND_PX = 1600  # legend image pixels per frame height (2 per screen pixel of an 800 px high view)
_LEGEND_ROW, _LEGEND_PAD, _LEGEND_BAR = 52, 14, 420  # px of that image: one row, the padding, the score bar's length
_LEGEND_DEPTH = 0.1  # m in front of the camera (its near plane is at 0.01 m)


# ---- inputs --------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class Candidate:
    """One row of a label dataset, with the labels of the other grasps of its pick/place.

    Attributes:
        candidate_id, grasp_id, support_face_i: the row's ids; support face 0..5.
        T_W_Oi, T_Oi_G, T_W_Of: (7,) poses.
        fail_segment: first failing template segment 0..4, or None (none / not computed).
        q_waypoints: (6, 7) rad, the labels' fixed branch at P(i)..G(f) (NaN where unsolved).
        run_config: the dataset's `wgp.config.RunConfig`.
        pair_grasp_id, pair_y_ik, pair_y_col: (n,) the grasps labelled for the same pick and place poses.
    """

    candidate_id: int
    grasp_id: int
    support_face_i: int
    T_W_Oi: np.ndarray
    T_Oi_G: np.ndarray
    T_W_Of: np.ndarray
    fail_segment: int | None
    q_waypoints: np.ndarray
    run_config: object
    pair_grasp_id: np.ndarray
    pair_y_ik: np.ndarray
    pair_y_col: np.ndarray


_POSE_KEYS = (*POSE_COLUMNS["pick"], *POSE_COLUMNS["place"])


def load_candidate(data, candidate_id: int) -> Candidate:
    """The row `candidate_id` of the label dataset `data` (DatasetError if missing, InputError if no such row)."""
    from wgp.config import run_config_from_dict
    from wgp.dataset import LabelDataset, open_dataset

    ds = open_dataset(data)
    index = ds.to_numpy(["candidate_id", "grasp_id", "y_ik", "y_col", *_POSE_KEYS])
    hit = np.flatnonzero(index["candidate_id"] == int(candidate_id))
    if hit.size == 0:
        ids = index["candidate_id"]
        span = f"{ids.min()}..{ids.max()}" if ids.size else "none"
        raise InputError(f"--candidate {candidate_id} is not in {data} (candidate ids: {span})")
    row = int(hit[0])
    offsets = np.cumsum([0, *(int(s["rows"]) for s in sorted(ds.manifest["shards"], key=lambda s: s["index"]))])
    shard = int(np.searchsorted(offsets, row, side="right") - 1)
    one = LabelDataset(path=ds.path, manifest=ds.manifest, shard_paths=(ds.shard_paths[shard],))
    cols = one.to_numpy(["T_W_Oi", "T_Oi_G", "T_W_Of", "fail_segment", "q_waypoints"])
    r = row - int(offsets[shard])
    same = np.all([np.isclose(index[k], index[k][row]) for k in _POSE_KEYS], axis=0)
    fail = float(cols["fail_segment"][r])
    return Candidate(
        candidate_id=int(candidate_id), grasp_id=int(index["grasp_id"][row]), support_face_i=int(index["support_face_i"][row]),
        T_W_Oi=cols["T_W_Oi"][r].astype(np.float64), T_Oi_G=cols["T_Oi_G"][r].astype(np.float64),
        T_W_Of=cols["T_W_Of"][r].astype(np.float64),
        fail_segment=int(fail) if math.isfinite(fail) and fail >= 0 else None,
        q_waypoints=np.asarray(cols["q_waypoints"][r], np.float64).reshape(6, 7),
        run_config=run_config_from_dict(ds.manifest["config"]),
        pair_grasp_id=index["grasp_id"][same].astype(np.int64), pair_y_ik=index["y_ik"][same].astype(np.int8),
        pair_y_col=index["y_col"][same].astype(np.int8),
    )


@dataclass(frozen=True, eq=False)
class Trajectory:
    """An executed trajectory: `rate` Hz, phase (T,) int, q (T, 9) arm rad + fingers m, object_pose (T, 7).

    `data` is the label dataset the exec-sim run sampled (from its exec.json), or None.
    """

    candidate_id: int
    rate: float
    phase: np.ndarray
    q: np.ndarray
    object_pose: np.ndarray
    data: Path | None = None


def read_trajectory(exec_dir, candidate_id: int | None = None) -> Trajectory:
    """The trajectory of `candidate_id` (default: the first recorded) in the `wgp exec-sim` run `exec_dir`."""
    import pyarrow.parquet as pq

    exec_dir = Path(exec_dir)
    manifest = read_run_manifest(exec_dir, EXEC_MANIFEST, EXEC_FORMAT, prefix="--exec ")
    files = [exec_dir / e["file"] for s in sorted(manifest.get("shards", []), key=lambda s: s["index"])
             for e in s.get("extra", []) if e["file"].startswith("trajectories/")]
    seen = 0
    for file in files:
        try:
            ids = pq.read_table(file, columns=["candidate_id"]).column(0).to_numpy()
        except (OSError, ValueError) as e:
            raise DatasetError(f"--exec trajectory shard {file} cannot be read: {str(e).splitlines()[0]}") from None
        seen += ids.size
        hit = np.flatnonzero(ids == candidate_id) if candidate_id is not None else np.arange(min(ids.size, 1))
        if hit.size:
            t = pq.read_table(file).slice(int(hit[0]), 1).to_pylist()[0]
            data = manifest.get("data")
            return Trajectory(candidate_id=int(t["candidate_id"]), rate=float(t["rate"]),
                              phase=np.asarray(t["phase"], np.int64), q=np.asarray(t["q"], np.float64).reshape(-1, 9),
                              object_pose=np.asarray(t["object_pose"], np.float64).reshape(-1, 7),
                              data=Path(data) if data else None)
    if candidate_id is None:
        raise DatasetError(f"--exec {exec_dir} holds no trajectories yet")
    raise InputError(f"--candidate {candidate_id} has no trajectory in --exec {exec_dir} "
                     f"({seen} recorded; candidates that failed the IK gate or planning have none)")


# ---- geometry ------------------------------------------------------------------------------------

def _matrix(pose) -> np.ndarray:
    from wgp.transforms import pose_to_matrix

    return pose_to_matrix(pose)


def _material(color: int, opacity: float = 1.0):
    import meshcat.geometry as g

    return g.MeshLambertMaterial(color=int(color), opacity=float(opacity), transparent=opacity < 1.0)


def link_poses(robot, q) -> tuple[tuple[str, ...], np.ndarray]:
    """(link names, (T, L, 4, 4) world transforms) of configurations `q` (T, 7) arm rad or (T, 9) arm + fingers m.

    With 7 columns the fingers are fully open; with 9, each finger link (and the links below it) is moved
    along its prismatic joint's axis by its column, as the URDF joint would.
    """
    from warp_kernels import eval_fk

    q = np.atleast_2d(np.asarray(q, np.float64))
    dof, fingers = len(robot.arm_joints), len(robot.finger_joints)
    if q.ndim != 2 or q.shape[1] not in (dof, dof + fingers) or not np.all(np.isfinite(q)):
        raise InputError(f"q must be finite (T, {dof}) or (T, {dof + fingers}), got shape {q.shape}")
    names = robot.link_names
    if q.shape[1] == dof:
        return names, _matrix(eval_fk(robot.chain(), q[:, :dof].astype(np.float32)).numpy())
    M = _matrix(eval_fk(robot.chain(finger_opening=0.0), q[:, :dof].astype(np.float32)).numpy())  # (T, L, 4, 4)
    parent = {j.child: j.parent for j in robot.joints}
    for k, name in enumerate(robot.finger_joints):
        joint = robot.joint(name)
        f = names.index(joint.child)
        shift = np.tile(np.eye(4), (len(q), 1, 1))
        shift[:, :3, 3] = q[:, dof + k, None] * joint.axis
        F0 = M[:, f].copy()
        moved = F0 @ shift
        for i, link in enumerate(names):  # the finger link and every link below it
            a = link
            while a is not None and a != joint.child:
                a = parent.get(a)
            if a is not None:
                M[:, i] = moved @ np.linalg.inv(F0) @ M[:, i]
    return names, M


def draw_scene(vis, scene) -> None:
    """The pedestals and the table slab as boxes under ``scene/``."""
    import meshcat.geometry as g

    centers, half = scene.environment_boxes(include_table=True)
    for k, (c, h) in enumerate(zip(centers, half)):
        node = vis[f"scene/box_{k}"]
        node.set_object(g.Box((2 * h).tolist()), _material(_TABLE_COLOR if k >= scene.pedestal_count else _PEDESTAL_COLOR))
        T = np.eye(4)
        T[:3, 3] = c
        node.set_transform(T)


def frame_camera(vis, points, *, margin: float = 0.0) -> dict:
    """Aim meshcat's camera at the centre of the box around `points` (N, 3) m, world frame, from the front-right above,
    as close as keeps every point, grown to a ball of radius `margin` m, within `_FILL` of a window at least
    `_MIN_ASPECT` wide; hide the grid and the axes.

    meshcat 0.3.2's viewer orbits about, and looks at, the origin of its scene: its orbit controls' target stays at
    (0, 0, 0) and it has no ``set_target`` command (later meshcat versions do), so a transform on
    ``/Cameras/default`` moves the camera but not where it looks. Instead the drawing (`vis`, ``/meshcat``) is
    translated by -centre, which puts the box's centre at that origin, and the camera (``/Cameras/default/rotated``:
    a Y-up frame) sits on the view direction from it. A mouse orbits about the box's centre, live and in the export.

    Returns:
        {"target": (3,) the box's centre, "eye": (3,) the camera}, m, world frame.
    """
    pts = np.asarray(points, np.float64).reshape(-1, 3)
    target = (pts.min(axis=0) + pts.max(axis=0)) / 2
    q = pts - target
    back = _VIEW_FROM / np.linalg.norm(_VIEW_FROM)  # target -> camera
    right = np.cross(-back, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, -back)
    tan = math.tan(math.radians(_FOV_Y) / 2) * _FILL
    # each point, grown to a ball of radius `margin`, inside the frame: its offset across the view <= depth * tan
    dist = float(np.max(q @ back + np.maximum((np.abs(q @ up) + margin) / tan,
                                              (np.abs(q @ right) + margin) / (tan * _MIN_ASPECT))))
    eye = dist * back
    T = np.eye(4)
    T[:3, 3] = -target
    vis.set_transform(T)
    vis["/Cameras/default/rotated/<object>"].set_property("position", [eye[0], eye[2], -eye[1]])
    vis["/Grid"].set_property("visible", False)
    vis["/Axes"].set_property("visible", False)  # they stand at the scene's origin: the framed centre, not the world's
    return {"target": target, "eye": target + eye}


def draw_robot(vis, robot, q) -> np.ndarray:
    """The robot's collision meshes under ``robot/<link>``, posed at `q` (7,) arm rad or (9,) with finger openings m.
    Returns the links' world transforms (L, 4, 4), in `robot.link_names` order."""
    import meshcat.geometry as g

    names, M = link_poses(robot, np.asarray(q, np.float64)[None])
    for link, mesh in robot.collision_meshes.items():
        node = vis[f"robot/{link}"]
        stl = g.StlMeshGeometry.from_stream(io.BytesIO(mesh.export(file_type="stl")))  # STL: the viewer gets face normals
        node.set_object(stl, _material(_ROBOT_COLOR))
        node.set_transform(M[0, names.index(link)])
    return M[0]


def draw_object(vis, path: str, size, T_W_O, *, color: int = _OBJECT_COLOR, opacity: float = 1.0) -> None:
    """A cuboid of edge lengths `size` (3,) m at pose `T_W_O` (7,) under `path`."""
    import meshcat.geometry as g

    node = vis[path]
    node.set_object(g.Box(np.asarray(size, np.float64).tolist()), _material(color, opacity))
    node.set_transform(_matrix(T_W_O))


def _score_color(s: float) -> int:
    """The grasp colour of score `s` in [0, 1]: red 0 -> green 1 (0xRRGGBB)."""
    s = float(np.clip(s, 0.0, 1.0))
    lo, hi = np.array([0xD6, 0x27, 0x28]), np.array([0x2C, 0xA0, 0x2C])
    r, gr, b = np.rint((1 - s) * lo + s * hi).astype(int)
    return int(r) << 16 | int(gr) << 8 | int(b)


def _gripper_marker(node, color: int, scale: float, opacity: float, thickness: float) -> None:
    """A U of thin boxes in the tool frame: fingers along +Z (approach) ending at the TCP, closing along Y;
    `scale` 1 is the Panda's open jaw (8 cm), `thickness` m the bar width."""
    import meshcat.geometry as g

    w, half, depth, stem, t = 0.08 * scale, 0.04 * scale, _MARKER_DEPTH * scale, _MARKER_STEM * scale, thickness
    mat = _material(color, opacity)
    parts = {"palm": ((t, w + t, t), (0, 0, -depth)), "left": ((t, t, depth), (0, half, -depth / 2)),
             "right": ((t, t, depth), (0, -half, -depth / 2)), "stem": ((t, t, stem), (0, 0, -depth - stem / 2))}
    for name, (lengths, offset) in parts.items():
        T = np.eye(4)
        T[:3, 3] = offset
        node[name].set_object(g.Box(list(lengths)), mat)
        node[name].set_transform(T)


def draw_grasps(vis, T_W_Oi, grasps, *, scores=None, labels=None, top: int = 3) -> np.ndarray:
    """Gripper markers under ``grasps/<grasp_id>`` at ᵂT_G = `T_W_Oi` ∘ ᴼT_G for each grasp of `grasps` (a GraspSet).

    Args:
        T_W_Oi: (7,) object pose.
        scores: (G,) in [0, 1]: colour red → green, the `top` best drawn larger and opaque.
        labels: (G,) str keys of the label colours ("feasible", "no_ik", "collision", "unknown"), used without scores.

    Returns:
        (k,) int64 rows of the highlighted grasps, best first (empty without scores).
    """
    from wgp.ranking import top_k
    from wgp.transforms import pose_mul

    G = len(grasps)
    T_W_G = _matrix(pose_mul(np.broadcast_to(np.asarray(T_W_Oi, np.float64), (G, 7)), grasps.T_O_G))
    best = top_k(np.asarray(scores, np.float64), min(top, G)) if scores is not None and G else np.zeros(0, np.int64)
    for k in range(G):
        node = vis[f"grasps/{int(grasps.grasp_id[k])}"]
        if scores is not None:
            color = _score_color(scores[k])
        else:
            color = _LABEL_COLORS[labels[k] if labels is not None else "unknown"]
        highlighted = k in best
        _gripper_marker(node, color, *((1.0, 1.0, 0.006) if highlighted else (0.5, 0.6, 0.003)))
        node.set_transform(T_W_G[k])
    return best


def _rgb(color: int) -> tuple[float, float, float]:
    """0xRRGGBB as (r, g, b) in [0, 1]."""
    return ((color >> 16) & 255) / 255, ((color >> 8) & 255) / 255, (color & 255) / 255


def _legend_png(rows) -> tuple[bytes, tuple[int, int]]:
    """The legend as PNG bytes and its (width, height) px: one line per row (kind, value, text), top to bottom; kind
    "box" (a swatch of colour `value`), "ghost" (a translucent swatch), "line" (a line of colour `value`), "bar" (the
    score colours 0 -> 1, the range `value` (lo, hi) boxed) or "note" (text only). Its texts are also the PNG's
    Description."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import FancyBboxPatch, Rectangle

    R, P = _LEGEND_ROW, _LEGEND_PAD
    H = 2 * P + R * len(rows)
    fig = Figure(figsize=(20, H / 100), dpi=100)  # 1 data unit = 1 px; the width is cut to the text below
    canvas = FigureCanvasAgg(fig)  # no pyplot: the backend of other figures stays as it is
    fig.patch.set_alpha(0.0)
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set(xlim=(0, 2000), ylim=(H, 0))
    ax.axis("off")
    x0, x1 = P + 6, P + 6 + 0.6 * R  # the key's left and right edges
    texts = []
    for i, (kind, value, text) in enumerate(rows):
        y = P + (i + 0.5) * R  # the row's centre line
        if kind == "bar":
            b0, b1 = x1 + 40, x1 + 40 + _LEGEND_BAR
            ramp = np.array([[_rgb(_score_color(v)) for v in np.linspace(0, 1, 256)]])  # (1, 256, 3)
            ax.imshow(ramp, extent=(b0, b1, y + 0.25 * R, y - 0.25 * R), aspect="auto",
                      interpolation="bilinear")
            lo, hi = (b0 + v * (b1 - b0) for v in value)
            ax.add_patch(Rectangle((lo, y - 0.38 * R), max(hi - lo, 2.0), 0.76 * R, fill=False, ec="black", lw=2.5))
            texts += [ax.text(b0 - 10, y, "0", ha="right", va="center", fontsize=17),
                      ax.text(b1 + 10, y, "1", ha="left", va="center", fontsize=17)]
            continue
        if kind in ("box", "ghost"):
            ax.add_patch(Rectangle((x0, y - 0.3 * R), x1 - x0, 0.6 * R, fc=_rgb(value), ec="#333333", lw=1,
                                   alpha=0.4 if kind == "ghost" else 1.0))
        elif kind == "line":
            ax.plot([x0, x1], [y, y], color=_rgb(value), lw=5, solid_capstyle="butt")
        texts.append(ax.text(x1 + 16, y, text, va="center", fontsize=17, color="#111111"))
    renderer = canvas.get_renderer()
    right = max(ax.transData.inverted().transform(t.get_window_extent(renderer))[1, 0] for t in texts)
    W = int(math.ceil(right)) + P + 6
    fig.set_size_inches(W / 100, H / 100)
    ax.set_xlim(0, W)
    ax.add_patch(FancyBboxPatch((3, 3), W - 6, H - 6, boxstyle="round,pad=0,rounding_size=14", fc=(1, 1, 1, 0.88),
                                ec="#777777", lw=1.5, zorder=-1))  # under the keys
    out = io.BytesIO()
    fig.savefig(out, format="png", metadata={"Description": "\n".join(t for _, _, t in rows if t)})
    return out.getvalue(), (W, H)


def draw_legend(vis, rows) -> None:
    """A key to the colours (`rows`: see `_legend_png`) fixed to the top-left corner of the camera's frame, live and in
    the export, under ``/Cameras/default/rotated/<object>/legend``: an unlit textured card drawn over the scene."""
    import meshcat.geometry as g

    png, (W, H) = _legend_png(rows)
    frame = 2 * _LEGEND_DEPTH * math.tan(math.radians(_FOV_Y) / 2)  # the frame's height at the card, m
    w, h, gap = W / _LEGEND_PX * frame, H / _LEGEND_PX * frame, 0.015 * frame
    node = vis[_LEGEND_PATH]
    node.set_object(g.Box([w, h, 1e-3 * w]), g.MeshBasicMaterial(map=g.ImageTexture(g.PngImage(png)), transparent=True,
                                                                 side=0, depthTest=False))  # front side only
    T = np.eye(4)
    T[:3, 3] = [-_MIN_ASPECT * frame / 2 + gap + w / 2, frame / 2 - gap - h / 2, -_LEGEND_DEPTH]  # camera frame: -Z ahead
    node.set_transform(T)


def draw_template_path(vis, samples, segment, fail_segment: int | None = None) -> int | None:
    """The TCP path `samples` (S, 7) as a line under ``template/``; from the first sample of `fail_segment`
    (`segment` (S,) gives each sample's segment) on it is red, with a red sphere there. Returns that sample's index."""
    import meshcat.geometry as g

    pts = np.asarray(samples, np.float64)[:, :3]
    segment = np.asarray(segment)
    fail_at = None
    if fail_segment is not None and np.any(segment == fail_segment):
        fail_at = int(np.flatnonzero(segment == fail_segment)[0])
    ok = pts if fail_at is None else pts[: fail_at + 1]
    vis["template/path"].set_object(g.Line(g.PointsGeometry(ok.T), g.LineBasicMaterial(color=_PATH_COLOR, linewidth=3)))
    failing = np.arange(len(pts)) >= (len(pts) if fail_at is None else fail_at)  # (S,)
    color = np.where(failing[:, None], _rgb(_FAIL_COLOR), _rgb(_PATH_COLOR))  # (S, 3): meshcat's points need their own
    vis["template/samples"].set_object(g.Points(g.PointsGeometry(pts.T, color=color.T), g.PointsMaterial(size=0.006)))
    if fail_at is not None:
        vis["template/failing"].set_object(g.Line(g.PointsGeometry(pts[fail_at:].T),
                                                  g.LineBasicMaterial(color=_FAIL_COLOR, linewidth=3)))
        vis["template/first_fail"].set_object(g.Sphere(0.012), _material(_FAIL_COLOR))
        T = np.eye(4)
        T[:3, 3] = pts[fail_at]
        vis["template/first_fail"].set_transform(T)
    return fail_at


def animate_trajectory(vis, robot, q, object_pose, rate: float, *, play: bool = True):
    """A meshcat `Animation` of the links at `q` (T, 9) and the object at `object_pose` (T, 7), `rate` Hz; set on `vis`.

    Trajectories longer than `_MAX_FRAMES` samples are strided (the timing is kept). Returns the Animation.
    """
    from meshcat.animation import Animation

    q, object_pose = np.asarray(q, np.float64), np.asarray(object_pose, np.float64)
    if len(q) == 0 or len(object_pose) != len(q) or not rate > 0:
        raise InputError(f"a trajectory needs T >= 1 samples of q and object_pose at a rate > 0 Hz, "
                         f"got {len(q)}, {len(object_pose)} at {rate} Hz")
    stride = max(1, math.ceil(len(q) / _MAX_FRAMES))
    rows = np.unique(np.r_[np.arange(0, len(q), stride), len(q) - 1])
    names, M = link_poses(robot, q[rows])
    M_obj = _matrix(object_pose[rows])
    anim = Animation(default_framerate=float(rate))
    links = [(names.index(link), link) for link in robot.collision_meshes]
    for t, row in enumerate(rows):
        with anim.at_frame(vis, int(row)) as frame:
            for i, link in links:
                frame[f"robot/{link}"].set_transform(M[t, i])
            frame["object"].set_transform(M_obj[t])
    vis.set_animation(anim, play=play, repetitions=1)
    return anim


# ---- the whole view ------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class ViewInputs:
    """Everything a view shows, read and checked before anything is drawn (`load_view`).

    Attributes:
        robot: the `wgp.robot.Robot`.
        run_config: the dataset's RunConfig (the defaults without a dataset).
        candidate: the label row shown, or None.
        trajectory: the executed trajectory played, or None.
        model: (model, run info) of `wgp.train.load_model`, or None.
    """

    robot: object
    run_config: object
    candidate: Candidate | None
    trajectory: Trajectory | None
    model: tuple | None


def load_view(*, data=None, candidate_id: int | None = None, exec_dir=None, ckpt=None, robot=None) -> ViewInputs:
    """Read and check the inputs of a view (WgpError on a missing or bad one).

    Args:
        data: label dataset directory; with `candidate_id`, the candidate to show (default: the exec-sim run's dataset).
        candidate_id: the candidate; with `exec_dir` alone, default the run's first trajectory.
        exec_dir: a `wgp exec-sim` output directory: play the candidate's trajectory.
        ckpt: a `wgp train` run: colour the grasps by its score (else by the stored labels).
        robot: a `wgp.robot.Robot` (default the Panda).
    """
    from wgp.config import RunConfig
    from wgp.robot import load_robot

    traj = read_trajectory(exec_dir, candidate_id) if exec_dir is not None else None
    if traj is not None:
        candidate_id = traj.candidate_id
        if data is None and traj.data is not None and (traj.data / "manifest.json").is_file():
            data = traj.data
    if data is not None and candidate_id is None:
        raise InputError("--data needs --candidate ID (the candidate_id of a row)")
    if ckpt is not None and data is None:
        raise InputError("--ckpt needs a candidate: give --data DIR --candidate ID (or --exec DIR)")
    cand = load_candidate(data, candidate_id) if data is not None else None
    model = None
    if ckpt is not None:
        from wgp.train import load_model

        model = load_model(ckpt)
    return ViewInputs(robot=load_robot() if robot is None else robot,
                      run_config=cand.run_config if cand is not None else RunConfig(), candidate=cand, trajectory=traj,
                      model=model)


def draw_view(vis, inputs: ViewInputs, *, wide: bool = False) -> dict:
    """Draw the scene, the robot, the candidate's object, target, grasp pool and template path, and its trajectory;
    frame the candidate (object at pick and place, grasp markers, path; `wide`: the whole workspace) and key its
    colours in a legend at the top left.

    Returns:
        {"candidate_id", "grasps" (markers drawn), "top" (grasp ids highlighted, best first), "colored_by"
         ("score", "label" or None), "score_range" ((lo, hi) of the pool's scores or None), "fail_sample" (index of
         the marked template sample or None), "frames" (trajectory samples, 0 if none), "camera" (`frame_camera`'s
         target and eye), "legend" (the legend's lines, empty without a candidate)}.
    """
    from wgp.grasps import generate_grasps
    from wgp.ranking import surviving_pool
    from wgp.scene import build_scene
    from wgp.template import SEGMENTS, template_path

    robot, config, cand, traj = inputs.robot, inputs.run_config, inputs.candidate, inputs.trajectory
    scene = build_scene(config.scene)
    cid = cand.candidate_id if cand is not None else traj.candidate_id if traj is not None else None
    summary = {"candidate_id": cid, "grasps": 0, "top": [], "colored_by": None, "score_range": None, "fail_sample": None,
               "frames": 0, "legend": []}

    vis.delete()
    vis[_LEGEND_PATH].delete()
    draw_scene(vis, scene)
    if traj is not None:
        q0 = traj.q[0]
    elif cand is not None and np.all(np.isfinite(cand.q_waypoints[1])):
        q0 = cand.q_waypoints[1]  # the labels' branch at G(i)
    else:
        q0 = READY_Q
    links = draw_robot(vis, robot, q0)
    framed, rows = [], []  # (n, 3) world points the camera frames; the legend's rows
    if cand is not None:
        draw_object(vis, "target", scene.cuboid_size, cand.T_W_Of, color=_TARGET_COLOR, opacity=0.35)
        grasps = generate_grasps(config.grasps, scene.cuboid_size)
        grasps = grasps.take(surviving_pool(grasps.face, cand.support_face_i))
        scores = labels = None
        if inputs.model is not None:
            from wgp.train import score_pool

            scores = score_pool(*inputs.model, cand.T_W_Oi, cand.T_W_Of, grasps)
            summary["colored_by"] = "score"
        else:
            lookup = {int(g): (int(a), int(b)) for g, a, b in zip(cand.pair_grasp_id, cand.pair_y_ik, cand.pair_y_col)}
            labels = [_label_key(*lookup[int(g)]) if int(g) in lookup else "unknown" for g in grasps.grasp_id]
            summary["colored_by"] = "label"
        best = draw_grasps(vis, cand.T_W_Oi, grasps, scores=scores, labels=labels)
        summary["grasps"] = len(grasps)
        summary["top"] = [int(grasps.grasp_id[k]) for k in best]
        path = template_path(cand.T_W_Oi, cand.T_W_Of, cand.T_Oi_G, config.template, "full")
        n = int(path.counts)
        summary["fail_sample"] = draw_template_path(vis, path.samples[:n], path.segment[:n], cand.fail_segment)
        framed += [scene.corners(cand.T_W_Oi), scene.corners(cand.T_W_Of), path.samples[:n, :3]]
        if scores is not None and len(grasps):
            lo, hi = float(np.min(scores)), float(np.max(scores))
            summary["score_range"] = (lo, hi)
            rows += [("note", None, "grasp colour: model score, red 0 → green 1"), ("bar", (lo, hi), ""),
                     ("note", None, f"this pool (boxed): {lo:.2f} – {hi:.2f}, {len(grasps)} grasps; large: top {len(best)}")]
        elif labels is not None:
            rows += [("box", _LABEL_COLORS[k], f"grasp: {_LABEL_NAMES[k]} ({labels.count(k)})")
                     for k in _LABEL_COLORS if k in labels]
        rows += [("box", _OBJECT_COLOR, "object at pick"), ("ghost", _TARGET_COLOR, "its target at place"),
                 ("line", _PATH_COLOR, "template path P(i) → G(i) → L(i) → L(f) → P(f) → G(f)")]
        if summary["fail_sample"] is not None:
            rows.append(("line", _FAIL_COLOR, f"from the first failing segment ({SEGMENTS[cand.fail_segment].name}) on"))
    if cand is not None or traj is not None:
        draw_object(vis, "object", scene.cuboid_size, cand.T_W_Oi if cand is not None else traj.object_pose[0])
    if traj is not None:
        animate_trajectory(vis, robot, traj.q, traj.object_pose, traj.rate)
        summary["frames"] = len(traj.q)
        framed.append(scene.corners(traj.object_pose).reshape(-1, 3))
        rows.append(("note", None, f"executed trajectory: {len(traj.q)} samples at {traj.rate:g} Hz (Animations: play)"))
    if wide or not framed:
        centers, half = scene.environment_boxes(include_table=True)
        summary["camera"] = frame_camera(vis, np.vstack([centers - half, centers + half, links[:, :3, 3]]))
    else:
        summary["camera"] = frame_camera(vis, np.vstack(framed), margin=_MARKER_DEPTH + _MARKER_STEM)
    if rows:
        draw_legend(vis, rows)
        summary["legend"] = [text for _, _, text in rows if text]
    return summary


def build_view(vis, *, wide: bool = False, **kwargs) -> dict:
    """`draw_view(vis, load_view(**kwargs), wide=wide)`: read the inputs (see `load_view`), draw them, return the summary."""
    return draw_view(vis, load_view(**kwargs), wide=wide)


def _label_key(y_ik: int, y_col: int) -> str:
    if y_ik == 0:
        return "no_ik"
    if y_col == 0:
        return "collision"
    return "feasible" if y_ik == 1 and y_col == 1 else "unknown"


