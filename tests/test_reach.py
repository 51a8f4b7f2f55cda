"""The reachable-workspace rule (`wgp.reach`): the rectangle rule on a hand-made map, and on the real robot a far
row of cells that the rule drops and that a reach bound proves unreachable for the pick template."""

import numpy as np
import pytest

from wgp.episodes import EpisodeConfig, valid_pick_basic
from wgp.errors import ConfigError
from wgp.grasps import GraspConfig, generate_grasps
from wgp.reach import ReachMap, reach_map, reachable_span
from wgp.scene import SIDE_SUPPORTS, SceneConfig, build_scene
from wgp.template import TemplateConfig, template_waypoints


def _map(cfg: SceneConfig, score: dict) -> ReachMap:
    scene = build_scene(cfg)
    s = np.array([score.get(tuple(c), 1.0) for c in scene.pedestal_cells.tolist()])
    return ReachMap(scene_config=cfg, cells=np.asarray(scene.pedestal_cells), centers=np.asarray(scene.pedestal_centers),
                    score=s, reachable=np.zeros((len(s), 1, 3), bool), pick_rate=s, spins=np.zeros(1))


def test_the_span_is_the_largest_rectangle_of_reachable_cells():
    # 4 x 4 cells of 0.2 m on x in [0, 0.8], y in [-0.4, 0.4]; the base drops (0, 1) and (0, 2). One far corner cell
    # below the threshold: 4 rows x 2 middle columns keep 6 cells, 3 rows x 4 columns keep 10: the latter wins.
    cfg = SceneConfig(workspace_x=(0.0, 0.8), workspace_y=(-0.4, 0.4))
    assert reachable_span(_map(cfg, {(3, 0): 0.2})) == ((0.0, 0.6), (-0.4, 0.4))
    assert reachable_span(_map(cfg, {})) == ((0.0, 0.8), (-0.4, 0.4))  # every cell reachable: the whole span
    assert reachable_span(_map(cfg, {(3, 0): 0.2}), threshold=0.2) == ((0.0, 0.8), (-0.4, 0.4))
    # a near side cell below the threshold: only the two middle columns remain, as deep as they are reachable
    assert reachable_span(_map(cfg, {(1, 0): 0.4, (3, 3): 0.0})) == ((0.0, 0.8), (-0.2, 0.2))
    with pytest.raises(ConfigError, match="threshold"):
        reachable_span(_map(cfg, {}), threshold=0.0)


def _reach_bound(chain, tcp) -> float:
    """An upper bound on the distance from the shoulder (joint 2's origin) to the TCP: the sum of the lengths of the
    link offsets after it (triangle inequality), whatever the joint angles."""
    X = np.asarray(chain.joint_X_p.numpy() if hasattr(chain.joint_X_p, "numpy") else chain.joint_X_p)
    names = list(chain.link_names)
    hand = names.index("panda_hand")
    return float(np.linalg.norm(X[3 : hand + 1, :3], axis=1).sum() + np.linalg.norm(tcp))


def test_a_cell_the_rule_drops_is_unreachable_for_the_pick_template(robot):
    chain = robot.chain()
    X = np.asarray(chain.joint_X_p.numpy() if hasattr(chain.joint_X_p, "numpy") else chain.joint_X_p)
    shoulder = X[1, :3]  # joint 2 turns about the point 0.333 m above the base
    bound = _reach_bound(chain, robot.tcp_offset)
    assert 1.0 < bound < 1.2  # the Panda: 0.316 + 0.0825 + 0.393 + 0.088 + 0.107 + 0.1034 m
    cfg = SceneConfig(workspace_x=(0.0, 1.4), workspace_y=(-0.2, 0.2))  # 7 x 2 cells, centres 0.1 ... 1.3 m out
    reach = reach_map(cfg, spins=1)
    span = reachable_span(reach)
    far = reach.centers[:, 0] > 1.25
    assert far.sum() == 2
    assert (reach.score[far] == 0).all() and span[0][1] <= 1.2, (reach.score, span)  # dropped by the rule
    # Independent proof: every G(i) of every valid grasp of every side-support pose at those cells lies beyond the bound.
    scene = build_scene(cfg)
    grasps = generate_grasps(GraspConfig(), np.asarray(cfg.cuboid_size))
    for p in np.flatnonzero(far):
        T = scene.object_pose(np.full(len(SIDE_SUPPORTS), p), np.array(SIDE_SUPPORTS), np.zeros(len(SIDE_SUPPORTS)))
        T = np.repeat(T, len(grasps), axis=0)
        T_O_G = np.tile(grasps.T_O_G, (len(SIDE_SUPPORTS), 1))
        valid = valid_pick_basic(T, T_O_G, np.tile(grasps.closing_width, len(SIDE_SUPPORTS)), EpisodeConfig())
        G = template_waypoints(T[valid], None, T_O_G[valid], TemplateConfig(), "pick")[:, 1]  # G(i)
        assert (np.linalg.norm(G[:, :3] - shoulder, axis=1) > bound).all()
    # and the near cells in the robot's own column are kept, with a feasible pick for most (pose, face) combinations
    near = (reach.centers[:, 0] < 0.4)
    assert (reach.score[near] >= 0.5).all() and span[0][1] >= 0.4


def test_wgp_reach_prints_the_span_and_draws_the_map(tmp_path):
    from wgp_cli import console_script as _cli

    plot = tmp_path / "reach.png"
    # 3 x 2 cells of 0.2 m, the two at the base dropped: 4 pedestals out to 0.5 m, each within easy reach
    r = _cli(["reach", "--preset", "quick", "--workspace-x", "0", "0.6", "--workspace-y", "-0.2", "0.2", "--spins", "2",
              "--plot", str(plot)])
    assert r.returncode == 0, r.stderr
    assert "reachable span (every cell ≥ 0.5): workspace_x = [0, 0.6], workspace_y = [-0.2, 0.2]" in r.stdout
    assert "the quick preset's span" in r.stdout and "differs" in r.stdout
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
