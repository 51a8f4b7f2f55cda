"""Draw the scene, the grasp lattice and one P/G/L template (the picture in docs/scene.md).

Run it from the repository root::

    python examples/plot_scene.py                      # writes docs/scene.png
    python examples/plot_scene.py --out /tmp/pics      # somewhere else
    python examples/plot_scene.py --test --out /tmp/t  # headless self-check (run by tests/test_scene.py)

What it does, in library calls:

1. `build_scene()` — the default workspace (x ∈ [-0.2, 0.8], y ∈ [-0.6, 0.6] m), the 5 × 6 grid of
   0.2 m pedestals minus the 4 cells under the robot base, the table and the cuboid.
2. `generate_grasps()` — Algorithm 1 on the 14.3 × 9.15 × 5.1 cm cuboid: 3 × 3 lattice × 2 rolls
   on the ±X and ±Y faces (the ±Z faces are wider than the 8 cm gripper opening).
3. `scene.object_pose(...)` for a pick and a place pose, then `template_path(...)` for the full
   P(i) → G(i) → L(i) → L(f) → P(f) → G(f) template of one grasp, sampled at ≤ 1 cm and ≤ 5°.

The figure has three panels: (a) the top view of the workspace (+X down the page, the robot base
at the top edge), (b) the lattice on the cuboid with each contact's tool axes (red x, green y =
closing, blue z = approach) and the corner letters, (c) the template in 3D.
`--test` also asserts the geometry it draws (counts, exact waypoints) and that the PNG is sane.
"""

import argparse
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Polygon, Rectangle  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402

from wgp.grasps import generate_grasps  # noqa: E402
from wgp.scene import CORNER_NAMES, CORNER_SIGNS, build_scene  # noqa: E402
from wgp.template import SEGMENTS, WAYPOINTS, TemplateConfig, template_path, template_waypoints  # noqa: E402
from wgp.transforms import pose_mul, quat_to_matrix  # noqa: E402

DOCS = Path(__file__).resolve().parents[1] / "docs"
_SEG_COLORS = ("tab:orange", "tab:purple", "tab:gray", "tab:cyan", "tab:olive")
# Box edges as pairs of indices into the corner order e, a, d, h, f, b, c, g.
_FACES_IDX = [(0, 1, 2, 3), (4, 5, 6, 7), (0, 1, 5, 4), (3, 2, 6, 7), (1, 2, 6, 5), (0, 3, 7, 4)]
_EDGES = [(0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4), (0, 4), (1, 5), (2, 6), (3, 7)]


def _example_case(scene, grasps):
    """Pick on pedestal cell (2, 1), place on cell (2, 4), cuboid standing on -Y, grasped on +Y from above."""
    cells = scene.pedestal_cells.tolist()
    pick, place = cells.index([2, 1]), cells.index([2, 4])
    T_W_Oi = scene.object_pose(pick, 3, 0.4)
    T_W_Of = scene.object_pose(place, 3, 2.0)
    g = int(np.flatnonzero((grasps.face == 2) & (grasps.u_frac == 0.5) & (grasps.v_frac == 0.5) & (grasps.roll == 0))[0])
    return pick, place, T_W_Oi, T_W_Of, g


def _draw_box3d(ax, corners, *, fill=None, alpha=0.25, **kw):
    for i, j in _EDGES:
        ax.plot(*corners[[i, j]].T, **kw)
    if fill is not None:
        quads = [corners[list(f)] for f in _FACES_IDX]
        ax.add_collection3d(Poly3DCollection(quads, facecolor=fill, alpha=alpha, edgecolor="none"))


def _box_corners(center, half):
    return np.asarray(center) + CORNER_SIGNS * np.asarray(half)


def _top_view(ax, scene, T_W_Oi, T_W_Of, path, pick, place):
    x0, x1, y0, y1 = scene.workspace
    sx, sy = scene.config.pedestal_size
    nx, ny = scene.grid_shape
    # Screen: horizontal = world y, vertical = world x pointing down (seen from above).
    kept = {tuple(c) for c in scene.pedestal_cells.tolist()}
    gx0, gy0 = scene.grid_origin
    for i in range(nx):
        for j in range(ny):
            cx, cy = gx0 + i * sx, gy0 + j * sy
            if (i, j) in kept:
                ax.add_patch(Rectangle((cy, cx), sy, sx, facecolor="0.85", edgecolor="0.4", lw=0.8))
            else:
                ax.add_patch(Rectangle((cy, cx), sy, sx, facecolor="none", edgecolor="tab:red", hatch="///", lw=0.8))
    for k, c in enumerate(scene.pedestal_centers):
        ax.text(c[1], c[0], str(k), ha="center", va="center", fontsize=7, color="0.35")
    fx0, fx1, fy0, fy1 = scene.base_footprint
    ax.add_patch(Rectangle((fy0, fx0), fy1 - fy0, fx1 - fx0, facecolor="0.25", edgecolor="k", alpha=0.8))
    ax.add_patch(Rectangle((y0, x0), y1 - y0, x1 - x0, facecolor="none", edgecolor="k", ls="--", lw=1.5))
    ax.annotate("", xy=(0, 0.15), xytext=(0, 0), arrowprops=dict(arrowstyle="->", color="tab:red", lw=2))
    ax.annotate("", xy=(0.15, 0), xytext=(0, 0), arrowprops=dict(arrowstyle="->", color="tab:green", lw=2))
    ax.text(0.005, 0.165, "x", color="tab:red", fontsize=9)
    ax.text(0.16, -0.01, "y", color="tab:green", fontsize=9)
    for T, color, name in ((T_W_Oi, "0.45", "pick"), (T_W_Of, "tab:green", "place")):
        c = scene.corners(T)
        pts = c[np.argsort(c[:, 2])[:4]][:, [1, 0]]  # the support face (lowest 4 corners) seen from above
        order = np.argsort(np.arctan2(pts[:, 1] - pts[:, 1].mean(), pts[:, 0] - pts[:, 0].mean()))
        ax.add_patch(Polygon(pts[order], closed=True, facecolor=color, edgecolor="k", alpha=0.7, label=f"cuboid at {name}"))
    n = int(path.counts)
    s = path.samples[:n]
    ax.scatter(s[:, 1], s[:, 0], s=4, c=[_SEG_COLORS[k] for k in path.segment[:n]], zorder=5)
    ax.set_xlim(y0 - 0.05, y1 + 0.05)
    ax.set_ylim(x1 + 0.05, x0 - 0.08)
    ax.set_aspect("equal")
    ax.set_xlabel("world y [m]")
    ax.set_ylabel("world x [m]  (robot faces +x, down the page)")
    ax.set_title(f"(a) top view: {scene.pedestal_count} pedestals, {nx}×{ny} grid,\n"
                 f"hatched cells dropped under the robot base (dark); pick #{pick}, place #{place}", fontsize=9)
    ax.legend(loc="lower right", fontsize=7)


def _lattice(ax, scene, grasps):
    size = scene.cuboid_size
    ident = np.array([0, 0, 0, 0, 0, 0, 1.0])
    c = scene.corners(ident)
    _draw_box3d(ax, c, color="k", lw=1)
    for name, p in zip(CORNER_NAMES, c):
        ax.text(*(p * 1.12), name, fontsize=9, color="tab:brown")
    sel = grasps.roll == 0.0
    contact = grasps.contact[sel]
    centre = (grasps.u_frac[sel] == 0.5) & (grasps.v_frac[sel] == 0.5)
    ax.scatter(*contact[~centre].T, color="k", s=10, depthshade=False)
    ax.scatter(*contact[centre].T, facecolor="white", edgecolor="k", s=28, depthshade=False)
    T = grasps.T_O_G[sel]
    R = quat_to_matrix(T[:, 3:])
    for axis, color in enumerate(("tab:red", "tab:green", "tab:blue")):
        ax.quiver(*T[:, :3].T, *(0.015 * R[:, :, axis]).T, color=color, lw=0.8, arrow_length_ratio=0.25)
    ax.set_box_aspect(tuple(size))
    lim = 0.5 * size + 0.015
    ax.set_xlim(-lim[0], lim[0]), ax.set_ylim(-lim[1], lim[1]), ax.set_zlim(-lim[2], lim[2])
    ax.set_xlabel("X_O"), ax.set_ylabel("Y_O"), ax.set_zlabel("Z_O")
    ax.view_init(elev=28, azim=-55)
    faces = np.bincount(grasps.face, minlength=6)
    ax.set_title(f"(b) grasp lattice (roll 0 shown): {len(grasps)} grasps,\n"
                 f"per face +X..-Z = {faces.tolist()}; tool axes at the TCP (r x, g closing, b approach)", fontsize=9)


def _template(ax, scene, T_W_Oi, T_W_Of, W, path, pick, place):
    for k in (pick, place):
        box = _box_corners(scene.pedestal_box_centers[k], scene.pedestal_half_extents[k])
        _draw_box3d(ax, box, color="0.65", lw=0.6, fill="0.8", alpha=0.3)
    _draw_box3d(ax, scene.corners(T_W_Oi), color="0.2", lw=1.2, fill="0.4", alpha=0.6)
    _draw_box3d(ax, scene.corners(T_W_Of), color="darkgreen", lw=1.2, fill="tab:green", alpha=0.6)
    n = int(path.counts)
    s = path.samples[:n]
    for k, seg in enumerate(SEGMENTS):
        m = path.segment[:n] == k
        ax.scatter(*s[m, :3].T, s=5, color=_SEG_COLORS[k], depthshade=False, label=seg.name)
    R = quat_to_matrix(W[:, 3:])
    ax.quiver(*W[:, :3].T, *(0.05 * R[:, :, 2]).T, color="tab:blue", lw=1, arrow_length_ratio=0.2)
    ax.quiver(*W[:, :3].T, *(0.03 * R[:, :, 1]).T, color="tab:green", lw=1, arrow_length_ratio=0.2)
    for name, p in zip(WAYPOINTS, W[:, :3]):
        label = f"{name[0]}({name[2]})"
        ax.text(p[0], p[1], p[2] + 0.012, label, fontsize=9, weight="bold")
    lo = np.minimum(s[:, :3].min(0), scene.pedestal_box_centers[[pick, place]].min(0) - 0.1)
    hi = np.maximum(s[:, :3].max(0), scene.pedestal_box_centers[[pick, place]].max(0) + 0.1)
    lo[2] = 0.0
    ax.set_xlim(lo[0], hi[0]), ax.set_ylim(lo[1], hi[1]), ax.set_zlim(0, hi[2])
    ax.set_box_aspect(tuple(hi - lo))
    ax.set_xticks(np.round(np.linspace(lo[0], hi[0], 3), 2))
    ax.set_xlabel("x [m]"), ax.set_ylabel("y [m]"), ax.set_zlabel("z [m]")
    ax.view_init(elev=24, azim=-62)
    ax.legend(loc="upper left", fontsize=7, bbox_to_anchor=(0.0, 0.95))
    ax.set_title(f"(c) template P(i)→G(i)→L(i)→L(f)→P(f)→G(f): {n} samples\n"
                 "(≤ 1 cm, ≤ 5°); grey = pick pose, green = place pose", fontsize=9)


def make_figure(out_dir: Path) -> tuple[list[Path], dict]:
    """Render the picture into `out_dir`; return the written paths and the drawn data (for the self-check)."""
    scene = build_scene()
    grasps = generate_grasps(cuboid_size=scene.cuboid_size)
    cfg = TemplateConfig()
    pick, place, T_W_Oi, T_W_Of, g = _example_case(scene, grasps)
    T_O_G = grasps.T_O_G[g]
    W = template_waypoints(T_W_Oi, T_W_Of, T_O_G, cfg)
    path = template_path(T_W_Oi, T_W_Of, T_O_G, cfg)

    fig = plt.figure(figsize=(20, 7))
    grid = fig.add_gridspec(1, 3, width_ratios=[1.0, 1.15, 1.35])
    _top_view(fig.add_subplot(grid[0]), scene, T_W_Oi, T_W_Of, path, pick, place)
    _lattice(fig.add_subplot(grid[1], projection="3d"), scene, grasps)
    _template(fig.add_subplot(grid[2], projection="3d"), scene, T_W_Oi, T_W_Of, W, path, pick, place)
    fig.tight_layout()
    out_dir.mkdir(parents=True, exist_ok=True)
    out = out_dir / "scene.png"
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return [out], dict(scene=scene, grasps=grasps, W=W, path=path, T_W_Oi=T_W_Oi, T_O_G=T_O_G, cfg=cfg)


def _self_check(written, data):
    scene, grasps, W, path = data["scene"], data["grasps"], data["W"], data["path"]
    assert scene.grid_shape == (5, 6) and scene.pedestal_count == 26, scene.pedestal_count
    assert len(grasps) == 72 and not np.any(grasps.face >= 4)
    assert np.array_equal(W[1], pose_mul(data["T_W_Oi"], data["T_O_G"])), "G(i) must be T_W_Oi ∘ T_O_G"
    n = int(path.counts)
    assert np.array_equal(path.samples[0], W[0]) and np.array_equal(path.samples[n - 1], W[-1])
    steps = np.linalg.norm(np.diff(path.samples[:n, :3], axis=0), axis=1)
    assert steps.max() <= data["cfg"].step_position + 1e-12
    assert abs(W[2, 2] - W[1, 2] - data["cfg"].lift_height) < 1e-12
    for p in written:
        img = plt.imread(p)
        assert img.shape[0] >= 500 and img.shape[1] >= 1500, img.shape
        assert img[..., :3].std() > 0.05, f"{p} looks blank"


def main(argv=None) -> list[Path]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=DOCS, help="output folder (default: docs/)")
    parser.add_argument("--test", action="store_true", help="assert the drawn geometry and the PNG")
    args = parser.parse_args(argv)
    written, data = make_figure(args.out)
    if args.test:
        _self_check(written, data)
    for p in written:
        print(f"wrote {p}")
    return written


if __name__ == "__main__":
    main(sys.argv[1:])
