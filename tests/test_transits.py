"""Transits that fail, reproduced from the paper preset's 10,000 executed candidates (runs/exec, seed 0): an invalid
start or goal fails at once as `plan_invalid`; a timeout whose start or goal lies within the planner's clearance
says which (`tight_start` / `tight_goal`). The reason is checked against python-fcl's exact clearance of the gate's
endpoints."""

import numpy as np
import pytest

from fcl_reference import FclReference
from sims.executor import ExecConfig, Executor
from sims.planner import PlannerConfig
from wgp.config import load_run_config
from wgp.context import make_robot_context
from wgp.scene import build_scene

# (candidate_id, T_W_Oi, T_Oi_G, T_W_Of) of the paper preset at seed 0, as stored (float32)
CANDIDATES = {
    "invalid_goal": (38293, [0.3, 0.1, 0.1715, -0.703251302242279, 0.0737399235367775, 0.703251302242279, 0.0737399235367775],
                     [-0.0535, -0.022875, 0.01275, 0.5, -0.5, 0.5, -0.5],
                     [0.3, 0.3, 0.14575, 0.7026832699775696, 0.07896997034549713, 0.07896997034549713, 0.7026832699775696]),
    "invalid_start": (72239, [0.1, -0.3, 0.14575, -0.6120501160621643, -0.35411110520362854, 0.35411110520362854, 0.6120501160621643],
                      [0.0535, 0.0, 0.0, 0.5, -0.5, -0.5, 0.5],
                      [0.5, 0.5, 0.14575, -0.5399105548858643, 0.45661425590515137, 0.45661425590515137, -0.5399105548858643]),
    "tight_goal": (475643, [0.1, -0.5, 0.1715, 0.5753509998321533, 0.4110610783100128, 0.5753509998321533, -0.4110610783100128],
                   [0.0, -0.02775, -0.01275, 0.0, 0.7071067690849304, 0.7071067690849304, 0.0],
                   [0.3, 0.1, 0.1715, 0.6516934037208557, 0.27440059185028076, 0.6516934037208557, -0.27440059185028076]),
    "tight_start": (583517, [0.5, 0.3, 0.14575, 0.003979591187089682, -0.7070955634117126, 0.7070955634117126, -0.003979591187089682],
                    [0.0535, 0.022875, -0.01275, 0.5, -0.5, -0.5, 0.5],
                    [0.5, 0.1, 0.14575, -0.5399105548858643, 0.45661425590515137, 0.45661425590515137, -0.5399105548858643]),
}
CLEARANCE = PlannerConfig().clearance  # 0.015 m


@pytest.fixture(scope="module")
def paper():
    """(run config, scene) of the paper preset."""
    config = load_run_config(preset="paper")
    return config, build_scene(config.scene)


@pytest.fixture(scope="module")
def executor(robot, paper):
    config, scene = paper
    ctx = make_robot_context(scene, template=config.template, labels=config.labels, robot=robot)
    return Executor(ctx, scene, ExecConfig(planner=PlannerConfig(timeout=0.5)))  # 3 solves of 0.5 s, not 2 s


@pytest.fixture(scope="module")
def exact(robot, paper):
    return FclReference(robot, paper[1])


def _run(executor, exact, name):
    """Gate and execute a candidate of CANDIDATES; returns (record, trajectory, fcl's query of its transit's L(i), L(f))."""
    _, *poses = CANDIDATES[name]
    T_W_Oi, T_O_G, T_W_Of = (np.asarray(p, np.float32).astype(np.float64) for p in poses)
    gate = executor.gate(T_W_Oi[None], T_O_G[None], T_W_Of[None])
    assert gate.ok[0], name
    ends = np.stack([gate.q_pick[0, gate.pick_count[0] - 1], gate.q_place[0, 0]]).astype(np.float64)
    rec, traj = executor.run(gate, 0, {"T_W_Oi": T_W_Oi, "T_O_G": T_O_G, "T_W_Of": T_W_Of}, 0)
    return rec, traj, exact.query(ends, T_O_G, cap=0.05)


@pytest.mark.parametrize("name, end", [("invalid_start", 0), ("invalid_goal", 1)])
def test_an_invalid_endpoint_fails_at_once_with_its_own_reason(executor, exact, name, end):
    rec, traj, ref = _run(executor, exact, name)
    assert ref["collides"][end] and not ref["collides"][1 - end], ref  # that endpoint really collides (here: self)
    assert (rec["plan_status"], rec["failure"], rec["planner_calls"], rec["plan"], traj) == (name, "plan_invalid", 0, False, None), rec
    assert rec["planning_time"] < 0.5  # no solve


@pytest.mark.parametrize("name, end", [("tight_start", 0), ("tight_goal", 1)])
def test_a_timeout_at_an_endpoint_within_the_clearance_names_it(executor, exact, name, end):
    rec, traj, ref = _run(executor, exact, name)
    assert not ref["collides"].any() and 0.0 < ref["clearance"][end] < CLEARANCE < ref["clearance"][1 - end], ref
    assert (rec["plan_status"], rec["failure"], rec["planner_calls"], rec["plan"], traj) == (name, "plan_timeout", 3, False, None), rec
    assert rec["planning_time"] >= 1.5  # every solve was spent
