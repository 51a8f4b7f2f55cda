"""The reachable workspace: which pedestal cells the Panda can pick from, by a stated rule.

The paper samples object poses "across the reachable workspace" inside a "safe span" (L188, L192)
and gives no numbers. We choose the span from the robot:

1. **Reach map** (`reach_map`): on a wide candidate grid (the scene's cells, base on the top edge),
   every side-support pose of the cuboid (support faces ±X, ±Y × `spins` grid spins) at every
   cell, with each of its three surviving grasp faces (the support face and ±Z excluded, as in the
   trials of Table 1). A (pose, grasp face) is *reachable* when some grasp of that face has a
   feasible pick template P(i) → G(i) → L(i): an in-limit IK branch free of collisions
   (`wgp.labels.pick_feasible`, the labeller's own pick side). A cell's score is the fraction of
   its (pose, grasp face) combinations that are reachable.
2. **Rule** (`reachable_span`): a cell is reachable when its score is at least `threshold`
   (default 0.5: half of the ways the trials' baseline may hold the object). The span is the
   largest rectangle x ∈ [0, x_max] × [-y_half, y_half] of whole cells (the base on its top edge,
   centred on the robot's y) whose every kept cell is reachable; ties go to the deeper rectangle.

`wgp reach --plot docs/reach.png` regenerates the map, the span and the plot; docs/scene.md shows it.
"""

import math
from dataclasses import dataclass

import numpy as np

from .episodes import EpisodeConfig, valid_pick_basic
from .errors import ConfigError
from .grasps import GraspConfig, generate_grasps
from .context import LabelConfig, make_robot_context
from .labels import pick_feasible
from .scene import SIDE_SUPPORTS, SceneConfig, build_scene
from .template import TemplateConfig

__all__ = ["ReachMap", "reach_map", "reachable_span"]


@dataclass(frozen=True)
class ReachMap:
    """Reach scores of the cells of a candidate scene.

    Attributes:
        scene_config: the candidate scene (its workspace is the candidate span).
        cells: (P, 2) int grid indices (ix, iy) of the pedestals.
        centers: (P, 3) pedestal top centres (m).
        score: (P,) fraction of (side-support pose, surviving grasp face) combinations reachable.
        reachable: (P, F·S, 3) bool, per pose (support face-major, then spin) and surviving grasp face.
        pick_rate: (P,) fraction of all (pose, valid grasp) pick templates that are feasible.
        spins: the grid spins (rad).
    """

    scene_config: SceneConfig
    cells: np.ndarray
    centers: np.ndarray
    score: np.ndarray
    reachable: np.ndarray
    pick_rate: np.ndarray
    spins: np.ndarray


def reach_map(scene_config: SceneConfig, *, grasps: GraspConfig = GraspConfig(), template: TemplateConfig = TemplateConfig(),
              labels: LabelConfig = LabelConfig(), episodes: EpisodeConfig = EpisodeConfig(), spins: int = 8,
              device: str = "cpu", progress=None) -> ReachMap:
    """Score every pedestal cell of `scene_config` (see the module docstring).

    Args:
        spins: grid spins per side support face, in [1, 72].
        progress: called as progress(cells_done, cells_total).
    """
    if not isinstance(spins, int) or not 1 <= spins <= 72:
        raise ConfigError(f"spins must be an integer in [1, 72], got {spins!r}")
    _check_candidate_span(scene_config)
    scene = build_scene(scene_config)
    gset = generate_grasps(grasps, np.asarray(scene_config.cuboid_size))
    ctx = make_robot_context(scene, template=template, labels=labels, device=device)
    spin = 2 * math.pi * np.arange(spins) / spins
    face = np.repeat(np.array(SIDE_SUPPORTS), spins)  # (O,) support face of each pose
    o_spin = np.tile(spin, len(SIDE_SUPPORTS))
    O, G = len(face), len(gset)
    P = scene.pedestal_count
    reachable = np.zeros((P, O, 3), bool)
    pick_rate = np.zeros(P)
    grasp_face = np.asarray(gset.face)
    if progress is not None:
        progress(0, P)
    for p in range(P):
        T_W_O = scene.object_pose(np.full(O, p), face, o_spin)  # (O, 7)
        T = np.repeat(T_W_O, G, axis=0)
        g = np.tile(np.arange(G), O)
        valid = valid_pick_basic(T, gset.T_O_G[g], gset.closing_width[g], episodes)
        ok = np.zeros(O * G, bool)
        rows = np.flatnonzero(valid)
        ok[rows] = pick_feasible(ctx, T[rows], gset.T_O_G[g[rows]])
        ok, valid = ok.reshape(O, G), valid.reshape(O, G)
        pick_rate[p] = ok.sum() / max(valid.sum(), 1)
        for o in range(O):
            faces = [f for f in SIDE_SUPPORTS if f != face[o]]
            reachable[p, o] = [ok[o, grasp_face == f].any() for f in faces]
        if progress is not None:
            progress(p + 1, P)
    return ReachMap(scene_config=scene_config, cells=np.asarray(scene.pedestal_cells), centers=np.asarray(scene.pedestal_centers),
                    score=reachable.mean(axis=(1, 2)), reachable=reachable, pick_rate=pick_rate, spins=spin)


def _check_candidate_span(cfg: SceneConfig) -> None:
    (x0, _), (y0, y1) = cfg.workspace_x, cfg.workspace_y
    if x0 != 0.0 or not math.isclose(-y0, y1):
        raise ConfigError(f"the candidate span must have workspace_x[0] = 0 and a symmetric workspace_y, got {cfg.workspace_x}, {cfg.workspace_y}")


def reachable_span(reach: ReachMap, *, threshold: float = 0.5) -> tuple[tuple[float, float], tuple[float, float]]:
    """(workspace_x, workspace_y) (m) of the largest rectangle of reachable cells (see the module docstring).

    The candidate scene must put the base on its top edge (workspace_x[0] = 0) and be symmetric in y.
    """
    cfg = reach.scene_config
    if not 0.0 < threshold <= 1.0:
        raise ConfigError(f"threshold must be in (0, 1], got {threshold!r}")
    _check_candidate_span(cfg)
    x0 = cfg.workspace_x[0]
    sx, sy = cfg.pedestal_size
    scene = build_scene(cfg)
    nx, ny = scene.grid_shape
    ok = {tuple(c): s >= threshold for c, s in zip(reach.cells.tolist(), reach.score)}
    best = None
    for depth in range(1, nx + 1):
        for half in range(1, ny // 2 + 1):  # columns each side of the centre line (an even grid is centred on y = 0)
            cols = range(ny // 2 - half, ny // 2 + half) if ny % 2 == 0 else range(ny // 2 - half + 1, ny // 2 + half)
            cells = [(i, j) for i in range(depth) for j in cols if (i, j) in ok]
            if cells and all(ok[c] for c in cells):
                key = (len(cells), depth)
                if best is None or key > best[0]:
                    width = len(cols) * sy
                    best = (key, (0.0, round(depth * sx + scene.grid_origin[0] - x0, 9)), (round(-width / 2, 9), round(width / 2, 9)))
    if best is None:
        raise ConfigError(f"no cell of the candidate span reaches the threshold {threshold}")
    return best[1], best[2]
