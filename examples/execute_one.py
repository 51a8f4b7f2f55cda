"""Execute one pick-and-place candidate in physics and play it back in meshcat.

Run it from the repository root::

    python examples/execute_one.py                       # execute, then serve the playback on 127.0.0.1
    python examples/execute_one.py --html /tmp/exec.html # write one self-contained HTML file instead
    python examples/execute_one.py --test --out /tmp/t   # headless self-check (run by tests/test_examples.py)

The candidate is hand-made, with a known outcome: the cuboid stands on its -X face on pedestal 16; a
centred top grasp (of its +X face, fingers closing across it, no roll) carries it 0.28 m to pedestal 11
with the same orientation. In library calls:

1. `wgp.scene.build_scene()`, `wgp.robot.load_robot()`, and
   `wgp.context.make_robot_context(scene, template=TemplateConfig(), labels=LabelConfig(), robot=robot)` —
   the labeller's robot, collision checker and P/G/L template, which the executed simulation reuses.
2. `sims.executor.Executor(ctx, scene)` — what an `exec-sim` worker builds once: the Newton (MuJoCo) world
   with the Panda and a free cuboid held by friction alone, and the OMPL RRT-Connect planner checked by
   our Warp collision kernels.
3. `executor.gate(...)` — the IK gate: one continuous in-limit IK branch along P(i)→G(i)→L(i) and one
   along L(f)→P(f)→G(f); `executor.run(gate, 0, candidate, seed)` — plans the transit, runs the physics at
   50 Hz (approach, close the fingers, lift, transit, descend, open, retreat, settle) and returns the
   outcome record (`success`, `failure`, the final position error `e_t` m and angle error `e_R` rad, ...)
   and the trajectory (`q` (T, 9) arm rad + finger openings m, `object_pose` (T, 7), `phase`, `contacts`).
4. `present.viewer` — `draw_scene`, `draw_robot`, `draw_object` (the cuboid, and its target as a green ghost),
   then `animate_trajectory(vis, robot, q, object_pose, rate)`, a meshcat animation of every link and the
   object (press play in the viewer's Animations panel); `server.publish(html)` exports it to one HTML file, or serves it without one.

`--test` asserts that the candidate succeeded, that the object ended within 2 cm of its target, that it
was carried (lifted above its start during the transit), and that the HTML file holds the animation.
"""

import argparse
import sys
from pathlib import Path

import numpy as np
from wgp import init_warp

init_warp()  # before anything starts Warp: no banner, no kernel-cache lines, no "no CUDA driver" line on a CPU machine
from sims.executor import PHASES, Executor  # noqa: E402
from present.server import LocalMeshcat  # noqa: E402
from present.viewer import animate_trajectory, draw_object, draw_robot, draw_scene  # noqa: E402
from wgp.grasps import generate_grasps  # noqa: E402
from wgp.context import LabelConfig, make_robot_context  # noqa: E402
from wgp.robot import load_robot  # noqa: E402
from wgp.scene import build_scene  # noqa: E402
from wgp.template import TemplateConfig  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
PICK, PLACE, SUPPORT_FACE, SPIN = 16, 11, 1, 0.3  # pedestals; the cuboid stands on -X (face 1), spun 0.3 rad
TOP_FACE = 0  # the +X face, on top when it stands on -X
SEED = 5  # the planner's seed


def centred_grasp(face: int) -> np.ndarray:
    """ᴼT_G (7,) of the lattice grasp at the centre of `face`, with no roll."""
    g = generate_grasps()
    ok = (g.face == face) & (g.u_frac == 0.5) & (g.v_frac == 0.5) & (g.roll == 0.0)
    return g.T_O_G[np.flatnonzero(ok)[0]]


def execute():
    """(scene, robot, executor, candidate, record, trajectory) of the hand-made candidate."""
    scene, robot = build_scene(), load_robot()
    ctx = make_robot_context(scene, template=TemplateConfig(), labels=LabelConfig(), robot=robot)
    executor = Executor(ctx, scene)
    candidate = {"T_W_Oi": scene.object_pose(PICK, SUPPORT_FACE, SPIN), "T_O_G": centred_grasp(TOP_FACE),
                 "T_W_Of": scene.object_pose(PLACE, SUPPORT_FACE, SPIN)}
    # pick_ids / ids key the IK gate's random seed streams (as in tests/test_exec_sim.py)
    gate = executor.gate(*(candidate[k][None] for k in ("T_W_Oi", "T_O_G", "T_W_Of")))
    record, traj = executor.run(gate, 0, candidate, SEED)
    return scene, robot, executor, candidate, record, traj


def draw(vis, scene, robot, candidate, traj, rate: float) -> None:
    """The scene, the robot and the object at the trajectory's start, the target ghost, and the playback."""
    vis.delete()
    draw_scene(vis, scene)
    draw_robot(vis, robot, traj["q"][0])
    draw_object(vis, "object", scene.cuboid_size, traj["object_pose"][0])
    draw_object(vis, "target", scene.cuboid_size, candidate["T_W_Of"], color=0x22CC44, opacity=0.35)
    animate_trajectory(vis, robot, traj["q"], traj["object_pose"], rate)


def _self_check(candidate, record, traj, html: Path) -> None:
    assert record["gate"] and record["plan"], record
    assert record["success"] and record["failure"] == "none", record
    assert record["e_t"] < 0.02 and record["e_R"] < np.radians(10), record
    final = np.asarray(traj["object_pose"][-1], np.float64)
    assert np.linalg.norm(final[:3] - candidate["T_W_Of"][:3]) < 0.02
    transit = traj["phase"] == PHASES.index("transit")
    assert transit.any() and traj["object_pose"][transit, 2].min() > candidate["T_W_Oi"][2] + 0.1, "not carried"
    text = html.read_text(encoding="utf-8")
    assert text.lstrip().startswith("<!DOCTYPE html>") and "MeshCat.Viewer" in text and len(text) > 100_000, len(text)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=REPO / "runs" / "example-exec", help="folder of the --test HTML")
    parser.add_argument("--html", type=Path, help="write the playback to this HTML file instead of serving it")
    parser.add_argument("--test", action="store_true", help="assert the outcome and the HTML export (default --html OUT/exec.html)")
    args = parser.parse_args(argv)
    if args.test and args.html is None:
        args.out.mkdir(parents=True, exist_ok=True)
        args.html = args.out / "exec.html"

    scene, robot, executor, candidate, record, traj = execute()
    print(f"gate {record['gate']}, plan {record['plan']} ({record['planner_calls']} planner call(s), "
          f"{record['planning_time']:.2f} s), outcome: {'success' if record['success'] else record['failure']}")
    if record.get("error"):
        print(f"error: {record['error']}")
    if traj is None:
        raise SystemExit("nothing ran in physics: no trajectory to play back")
    print(f"final error {100 * record['e_t']:.2f} cm, {np.degrees(record['e_R']):.2f} deg; {len(traj['q'])} samples "
          f"at {executor.rate:g} Hz ({record['sim_time']:.1f} s simulated in {record['physics_time']:.1f} s)")

    with LocalMeshcat() as server:
        draw(server.vis, scene, robot, candidate, traj, executor.rate)
        server.publish(args.html, hint="open it, press play under Animations; Ctrl-C to stop")
    if args.test:
        _self_check(candidate, record, traj, args.html)
        print("test passed")
    return record


if __name__ == "__main__":
    main(sys.argv[1:])
