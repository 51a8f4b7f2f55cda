"""Collision-check throughput and accuracy: robot + held cuboid vs the pedestal scene, against python-fcl.

Run: /work/venv/bin/python bench/collision.py [--n 262144] [--margin 0.025] [--repeats 5] [--ref-n 2000]

Throughput on identical random configurations (uniform within the joint limits, the cuboid held in
a side grasp): the primitive (box/plane, grid fast path) boolean check with the spheres only (the
broad phase) and with the exact narrow phase, and the mesh-SDF (`wp.Mesh`) boolean check.

Accuracy against the exact reference (`tests/fcl_reference.py`: python-fcl on the real link
meshes, the same allowed pairs), spheres only ("before") and with the narrow phase ("after"), on
(a) near-contact configurations (IK to TCP targets 0–60 mm above pedestal tops, robot only) and
(b) the uniform random ones (cuboid held). A false collision is a hit where the exact meshes are
more than 5 mm clear; a missed one is an exact collision we call free.
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import warp as wp

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
sys.path.insert(0, str(Path(__file__).resolve().parent))

_FALSE_BAND = 0.005  # m: a "collision" with the exact meshes further apart than this is false
_CAP = 0.01  # m: the reference's clearances saturate here

def _median_rate(fn, n, repeats):
    fn()
    wp.synchronize()
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        wp.synchronize()
        ts.append(time.perf_counter() - t0)
    return n / float(np.median(ts))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=262144)
    ap.add_argument("--margin", type=float, default=None)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--mesh-n", type=int, default=8192)
    ap.add_argument("--ref-n", type=int, default=2000)
    args = ap.parse_args()
    wp.config.quiet = True
    wp.init()

    from _common import machine_info
    from fcl_reference import FclReference, near_contact_configs

    from warp_kernels import cpu_thread_count
    from warp_kernels.sweep import check_collisions
    from wgp.collision import DEFAULT_MARGIN, CollisionChecker
    from wgp.robot import load_robot
    from wgp.scene import build_scene
    from wgp.transforms import matrix_to_quat, pose_inv

    margin = DEFAULT_MARGIN if args.margin is None else args.margin
    robot, scene = load_robot(), build_scene()
    chk = CollisionChecker(robot, scene, margin=margin)
    spheres = CollisionChecker(robot, scene, margin=margin, narrow_phase=False)
    chain = chk.chain
    print(f"{machine_info()}; threads {cpu_thread_count()}, device {chain.device}")
    print(f"model: {chk.sphere_count} spheres, margin {margin * 1000:.0f} mm, {chk.hulls.part_count} convex parts "
          f"({len(chk.hulls.data.vertex)} hull vertices), narrow_tol {chk.narrow_tol * 1000:g} mm, {len(chk.self_pairs)} self pairs, "
          f"{chk.env.grid_box_count} grid boxes + {chk.env.data.box_count} other + plane; mesh {len(chk.mesh_env.faces)} triangles")

    rng = np.random.default_rng(0)
    n = args.n
    q = rng.uniform(chain.q_lower, chain.q_upper, (n, chain.dof)).astype(np.float32)
    # side grasp: approach along the object's -X (into the +X face), closing across the 5.1 cm Z edge
    tool_z = np.array([-1.0, 0, 0])
    tool_y = np.array([0, 0, 1.0])
    R_O_G = np.stack([np.cross(tool_y, tool_z), tool_y, tool_z], axis=1)
    T_O_G = np.concatenate([[0.5 * 0.143 - 0.018, 0, 0], matrix_to_quat(R_O_G)])

    T_G_O = pose_inv(T_O_G)
    qw = wp.array(q, dtype=float, device=chain.device)
    mode = wp.array(np.ones(n, np.int32), dtype=wp.int32, device=chain.device)
    tgo = wp.array(np.tile(T_G_O, (n, 1)).astype(np.float32), dtype=wp.transform, device=chain.device)
    body = wp.empty((n, chain.link_count), dtype=wp.transform, device=chain.device)

    def run(env, k, held=True, hulls=None):
        return check_collisions(chk.model, env, qw[:k], object=chk.object, object_mode=mode[:k] if held else None,
                                T_G_O=tgo[:k], hulls=hulls, narrow_tol=chk.narrow_tol, body_q=body[:k])

    rate_robot = _median_rate(lambda: run(chk.env, n, held=False), n, args.repeats)
    rate_prim = _median_rate(lambda: run(chk.env, n), n, args.repeats)
    rate_narrow = _median_rate(lambda: run(chk.env, n, hulls=chk.hulls), n, args.repeats)
    hits = run(chk.env, n).numpy()
    hits_narrow = run(chk.env, n, hulls=chk.hulls).numpy()
    m = min(args.mesh_n, n)
    rate_mesh = _median_rate(lambda: run(chk.mesh_env, m), m, max(1, args.repeats // 2))
    hits_mesh = run(chk.mesh_env, m).numpy()
    print(f"primitive, robot only,     spheres : {rate_robot / 1e6:7.3f} M configs/s")
    print(f"primitive, robot + object, spheres : {rate_prim / 1e6:7.3f} M configs/s  (free {np.mean(hits == 0):.1%}, n {n})")
    print(f"primitive, robot + object, narrow  : {rate_narrow / 1e6:7.3f} M configs/s  (free {np.mean(hits_narrow == 0):.1%})  "
          f"ratio spheres/narrow {rate_prim / rate_narrow:.2f}x")
    print(f"mesh SDF,  robot + object, spheres : {rate_mesh / 1e6:7.3f} M configs/s  (n {m})  ratio primitive/mesh {rate_prim / rate_mesh:.1f}x")
    print(f"primitive vs mesh agreement, spheres (collides?): {np.mean((hits[:m] != 0) == (hits_mesh != 0)):.2%}")

    ref = FclReference(robot, scene, chain=chain)
    r = min(args.ref_n, n)
    sets = {  # name: (configurations, grasp, false-collision goal)
        "near-contact (robot only)": (near_contact_configs(robot, scene, r, seed=1, chain=chain), None, 0.01),
        "uniform random (cuboid held)": (q[:r].astype(np.float64), T_O_G, 0.005),
    }
    goals = []
    for name, (qs, grasp, goal) in sets.items():
        t0 = time.perf_counter()
        exact = ref.query(qs, grasp, cap=_CAP)
        rate_ref = len(qs) / (time.perf_counter() - t0)
        truth, clear = exact["collides"], exact["clearance"]
        print(f"{name}: n {len(qs)}, exact collisions {truth.mean():.1%}; python-fcl reference {rate_ref:,.0f} configs/s")
        for label, c in (("before (spheres)", spheres), ("after (narrow)  ", chk)):
            t0 = time.perf_counter()
            ours = c.check(qs, T_O_G=grasp)
            rate = len(qs) / (time.perf_counter() - t0)
            false = ours & (clear > _FALSE_BAND)
            worst = float(clear[ours & ~truth].max(initial=0.0))
            worst_s = f">= {_CAP * 1000:.0f}" if worst >= _CAP else f"{worst * 1000:.3f}"
            print(f"  {label}: false collisions {false.mean():6.2%} (exact > {_FALSE_BAND * 1000:.0f} mm clear; "
                  f"{np.mean(ours & ~truth):.2%} at any clearance, the clearest {worst_s} mm), missed {int(np.sum(truth & ~ours))}; "
                  f"{rate:,.0f} configs/s incl. upload, {rate / rate_ref:,.0f}x the reference")
        ok = false.mean() <= goal and not np.any(truth & ~ours)
        goals.append(f"goal {name}: false <= {goal:.1%}, none missed: {'met' if ok else 'NOT met'}")
    print(f"goal >= 1.0 M configs/s (primitive, robot + object, spheres): {'met' if rate_prim >= 1e6 else 'NOT met'}")
    print("\n".join(goals))


if __name__ == "__main__":
    main()
