"""OMPL RRT-Connect on the Warp collision checker (`sims.planner`): hand-made queries around one pillar.

The scene is one 0.14 × 0.14 × 0.45 m box in front of the robot (and the ground). The joint
configurations are IK solutions with the TCP pointing straight down, rounded to 1 mrad.
"""

import subprocess
import sys
from itertools import pairwise
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import warp as wp

from fcl_reference import FclReference
from sims.planner import Planner, PlannerConfig, path_is_valid, time_parameterize
from warp_kernels import eval_fk
from wgp.collision import CollisionChecker
from wgp.errors import ConfigError, InputError
from wgp.grasps import generate_grasps
from wgp.scene import FACES

ROOT = Path(__file__).resolve().parents[1]
_DENSE_STEP = 0.002  # rad, joint-space L2 step of the independent re-check: 10× finer than the planner's 0.02
_EXACT_SAMPLES = 40  # states of a path re-checked with python-fcl
PILLAR = SimpleNamespace(
    environment_boxes=lambda: (np.array([[0.55, 0.0, 0.225]]), np.array([[0.07, 0.07, 0.225]])),  # top at z = 0.45 m
    ground_z=0.0, cuboid_size=np.array([0.143, 0.0915, 0.051]),
)
LOW_RIGHT = np.array([-0.299, 0.16, -0.292, -2.225, 0.065, 2.369, 0.152])  # TCP (0.45, -0.3, 0.2)
LOW_LEFT = np.array([0.385, 0.154, 0.204, -2.234, -0.045, 2.385, 1.404])  # TCP (0.45, 0.3, 0.2)
HIGH_RIGHT = np.array([-0.136, 0.035, -0.134, -1.585, 0.005, 1.623, 0.515])  # TCP (0.55, -0.15, 0.5)
HIGH_LEFT = np.array([0.128, 0.031, 0.14, -1.591, -0.003, 1.629, 1.052])  # TCP (0.55, 0.15, 0.5)
OVER_PILLAR = np.array([-0.008, -0.031, 0.007, -1.663, 0.001, 1.636, 0.783])  # TCP (0.55, 0, 0.5): 5 cm above its top
IN_PILLAR = np.array([0.028, 0.037, -0.03, -2.094, 0.011, 2.128, 0.773])  # TCP (0.55, 0, 0.3): inside it
TCP = {"LOW_RIGHT": (0.45, -0.3, 0.2), "LOW_LEFT": (0.45, 0.3, 0.2), "HIGH_RIGHT": (0.55, -0.15, 0.5),
       "HIGH_LEFT": (0.55, 0.15, 0.5), "OVER_PILLAR": (0.55, 0.0, 0.5), "IN_PILLAR": (0.55, 0.0, 0.3)}


@pytest.fixture(scope="module", params=[d.alias for d in wp.get_devices()])
def checker(request, robot):
    return CollisionChecker(robot, PILLAR, device=request.param)


@pytest.fixture(scope="module")
def exact(robot):
    return FclReference(robot, PILLAR)


@pytest.fixture(scope="module")
def top_grasp():
    """T_O_G of a grasp at the centre of the cuboid's +X face: held tool-down, the cuboid hangs 0.125 m below the TCP."""
    g = generate_grasps()
    k = np.flatnonzero((g.face == FACES.index("+X")) & np.isclose(g.u_frac, 0.5) & np.isclose(g.v_frac, 0.5) & (g.tilt == 0))
    return g.T_O_G[k[0]]


def dense(path, step=_DENSE_STEP):
    """States along the straight segments of path (K, 7) at most `step` apart (L2): np.linspace, not the planner's interpolation."""
    return np.vstack([np.linspace(a, b, int(np.ceil(np.linalg.norm(b - a) / step)) + 1) for a, b in pairwise(path)])


def spread(q, n=_EXACT_SAMPLES):
    """n states of q (N, 7) evenly spread from the first to the last."""
    return q[np.linspace(0, len(q) - 1, n).round().astype(int)]


def test_hand_made_configurations_put_the_tcp_where_named(checker):
    names = list(TCP)
    bq = eval_fk(checker.chain, np.stack([globals()[n] for n in names])).numpy()
    tcp = bq[:, checker.chain.link_index("panda_hand_tcp"), :3]
    np.testing.assert_allclose(tcp, [TCP[n] for n in names], atol=0.005, err_msg=str(names))


def test_plan_around_the_pillar_is_free_under_a_dense_and_an_exact_recheck(checker, exact):
    straight = np.stack([LOW_RIGHT, LOW_LEFT])
    line = dense(straight)
    hits = checker.check(line)
    assert hits.any(), "the straight joint-space line should sweep the arm through the pillar"
    assert exact.query(line[np.flatnonzero(hits)[hits.sum() // 2]][None])["collides"][0]
    res = Planner(checker).plan(LOW_RIGHT, LOW_LEFT)
    assert res.success and res.status == "exact" and res.calls >= 1, res
    np.testing.assert_array_equal(res.path[[0, -1]], straight)
    assert res.states_checked > len(res.path) and res.planning_time > 0
    q = dense(res.path)
    assert not checker.check(q).any()
    assert not exact.query(spread(q))["collides"].any()


def test_same_seed_gives_the_same_path(checker):
    planner = Planner(checker, PlannerConfig(seed=3))
    a = planner.plan(LOW_RIGHT, LOW_LEFT)
    b = Planner(checker).plan(LOW_RIGHT, LOW_LEFT, seed=3)
    c = planner.plan(LOW_RIGHT, LOW_LEFT, seed=4)
    assert a.success and b.success and c.success
    np.testing.assert_array_equal(a.path, b.path)
    assert a.states_checked == b.states_checked
    assert a.path.shape != c.path.shape or not np.array_equal(a.path, c.path), "the seed should change the search"


def test_invalid_start_goal_and_timeout_statuses(checker, robot):
    planner = Planner(checker)
    outside = LOW_RIGHT.copy()
    outside[3] = robot.q_upper[3] + 0.1
    for q_start, q_goal, status in ((IN_PILLAR, LOW_LEFT, "invalid_start"), (LOW_RIGHT, IN_PILLAR, "invalid_goal"),
                                    (outside, LOW_LEFT, "invalid_start")):
        res = planner.plan(q_start, q_goal)
        assert (res.success, res.path, res.status, res.calls, res.states_checked) == (False, None, status, 0, 2), res
    res = Planner(checker, PlannerConfig(timeout=1e-3, attempts=2)).plan(LOW_RIGHT, LOW_LEFT)  # ~0.1 s of work
    assert (res.success, res.path, res.status, res.calls) == (False, None, "timeout", 2), res


def test_a_timeout_at_an_endpoint_within_the_clearance_says_so(checker, exact):
    """The hand 5.5 mm above the pillar top (a quarter of the way from OVER_PILLAR to IN_PILLAR): collision-free, but
    within the 15 mm every other checked state keeps. Solves cut short by a 1 ms timeout fail from or to there: all
    of them are spent and the status names the tight endpoint (both ends clear, it stays "timeout": the test above)."""
    tight = OVER_PILLAR + 0.175 * (IN_PILLAR - OVER_PILLAR)
    ref = exact.query(tight[None], cap=0.05)
    assert not ref["collides"][0] and 0.0 < ref["clearance"][0] < 0.015, ref
    planner = Planner(checker, PlannerConfig(timeout=1e-3, attempts=2))
    for q_start, q_goal, status in ((tight, LOW_LEFT, "tight_start"), (LOW_LEFT, tight, "tight_goal")):
        res = planner.plan(q_start, q_goal)
        assert (res.success, res.path, res.status, res.calls) == (False, None, status, 2), res
    res = Planner(checker, PlannerConfig(timeout=1e-3, attempts=2, clearance=0.0)).plan(tight, LOW_LEFT)
    assert res.status == "timeout", res  # without a clearance the same start is not tight


def test_bad_input_and_config_raise_one_line_errors(checker):
    planner = Planner(checker)
    for kwargs in ({"q_start": LOW_RIGHT[:6]}, {"q_goal": np.full(7, np.nan)}, {"T_O_G": np.zeros(7)}, {"seed": -1}):
        args = {"q_start": LOW_RIGHT, "q_goal": LOW_LEFT} | kwargs
        with pytest.raises(InputError):
            planner.plan(args.pop("q_start"), args.pop("q_goal"), **args)
    for field, value in (("range", 0.0), ("timeout", -1.0), ("resolution", 1.0), ("clearance", -0.01), ("attempts", 0), ("seed", 1.5),
                         ("simplify", 1), ("velocity_scale", 1.5), ("acceleration_limit", (1.0, -1.0))):
        with pytest.raises(ConfigError, match=f"planner.{field}") as err:
            PlannerConfig(**{field: value})
        assert "\n" not in str(err.value)
    assert planner.plan(LOW_RIGHT, LOW_LEFT, seed=2**31 - 1).success  # the largest seed a run derives (`seed_keys`)
    with pytest.raises(ConfigError, match="acceleration_limit must have 7 values .*, got 6"):
        Planner(checker, PlannerConfig(acceleration_limit=(10.0,) * 6))


def test_time_parameterization_stays_within_the_limits_and_stops_at_every_waypoint(checker):
    planner = Planner(checker)
    path = planner.plan(LOW_RIGHT, LOW_LEFT).path
    path = np.vstack([path[:2], path[1:]])  # a repeated waypoint takes no time
    rate = 500.0
    t, q = planner.trajectory(path, rate=rate)
    np.testing.assert_allclose(planner.v_max, 0.3 * checker.robot.velocity_limit)  # the default scales
    np.testing.assert_allclose(planner.a_max, 0.2 * np.array([15, 7.5, 10, 12.5, 15, 20, 20]))
    np.testing.assert_allclose(t, np.arange(len(t)) / rate)
    v, a = np.diff(q, axis=0) * rate, np.diff(q, 2, axis=0) * rate**2
    assert np.all(np.abs(v) <= planner.v_max * (1 + 1e-9)), np.abs(v).max(0) / planner.v_max
    assert np.all(np.abs(a) <= planner.a_max * (1 + 1e-6)), np.abs(a).max(0) / planner.a_max
    at = [np.flatnonzero((q == w).all(axis=1)) for w in path]
    assert all(len(i) for i in at) and np.all(np.diff([i[0] for i in at]) >= 0), "every waypoint is a sample, in order"
    for i in {int(i[0]) for i in at[1:-1]}:  # at rest there: the mean speed of the steps either side is below a_max / rate
        assert np.all(np.abs(v[[i - 1, i]]) <= planner.a_max / rate), "the motion stops at each waypoint"
    np.testing.assert_array_equal(q[[0, -1]], path[[0, -1]])
    assert not checker.check(q).any()


@pytest.mark.parametrize("distance, duration", [(1.0, 1.5), (0.1, 0.45)])
def test_time_parameterization_of_one_joint_matches_the_trapezoid(distance, duration):
    """v_max 1 rad/s, a_max 2 rad/s²: 1 rad cruises (0.5 s up, 0.5 s at 1 rad/s, 0.5 s down); 0.1 rad is a
    triangle of 2 × 0.2236 s, rounded up to whole 10 ms samples."""
    path = np.zeros((2, 7))
    path[1, 2] = distance
    t, q = time_parameterize(path, np.ones(7), np.full(7, 2.0), 100.0)
    assert t[-1] == pytest.approx(duration)
    assert np.abs(np.diff(q[:, 2])).max() * 100 <= 1.0 + 1e-9 and np.all(q[:, [0, 1, 3, 4, 5, 6]] == 0)


def test_held_cuboid_blocks_motions_the_bare_arm_may_make(checker, exact, top_grasp):
    edge = np.stack([HIGH_RIGHT, HIGH_LEFT])  # the TCP passes 5 cm over the pillar top
    assert path_is_valid(checker, edge, resolution=_DENSE_STEP)
    assert not path_is_valid(checker, edge, T_O_G=top_grasp, resolution=0.02)
    planner = Planner(checker)
    bare, held = planner.plan(*edge), planner.plan(*edge, T_O_G=top_grasp)
    assert bare.success and held.success and len(held.path) > 2, (bare, held)
    q = dense(held.path)
    assert not checker.check(q, T_O_G=top_grasp).any()
    assert not exact.query(spread(q), top_grasp)["collides"].any()
    assert planner.plan(HIGH_RIGHT, OVER_PILLAR).success
    assert planner.plan(HIGH_RIGHT, OVER_PILLAR, T_O_G=top_grasp).status == "invalid_goal"  # the cuboid sinks 7.5 cm into the top


def test_planning_prints_nothing_and_leaks_nothing_at_exit():
    """OMPL's console is silenced, and no OMPL object outlives `plan` (nanobind lists leaked instances at exit on stderr)."""
    code = (
        "import numpy as np\nfrom types import SimpleNamespace\n"
        "from wgp.collision import CollisionChecker\nfrom wgp.robot import load_robot\nfrom sims.planner import Planner\n"
        "box = SimpleNamespace(environment_boxes=lambda: (np.array([[0.55, 0, 0.225]]), np.array([[0.07, 0.07, 0.225]])), "
        "ground_z=0.0, cuboid_size=np.array([0.143, 0.0915, 0.051]))\n"
        f"res = Planner(CollisionChecker(load_robot(), box)).plan(np.array({LOW_RIGHT.tolist()}), np.array({LOW_LEFT.tolist()}))\n"
        "print(res.status)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=300, check=False)
    assert out.returncode == 0 and out.stdout.splitlines()[-1] == "exact", (out.stdout, out.stderr)
    for mark in ("nanobind", "leaked", "Info:", "Warning:", "Error:", "Debug:"):  # nanobind's leak report, OMPL's console
        assert mark not in out.stderr, out.stderr
