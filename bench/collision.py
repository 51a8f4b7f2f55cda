"""Collision-check throughput: robot (spheres) + held cuboid vs the pedestal scene.

Run: /work/venv/bin/python bench/collision.py [--n 262144] [--margin 0.025] [--repeats 5]

Paths on identical random configurations (uniform within the joint limits, the cuboid held in a
side grasp): the primitive (box/plane, grid fast path) boolean check, the mesh-SDF (`wp.Mesh`)
boolean check, and a brute-force numpy reference on the real meshes (every link-mesh vertex plus
surface samples at ~5 mm, and the cuboid's surface lattice, against the analytic boxes/plane).
Agreement is on "robot or object hits the environment" (the reference has no self-collision).
"""

import argparse
import os
import platform
import time

import numpy as np
import warp as wp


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


def _reference(robot, chk, q, T_O_G, centers, half, plane_z, spacing=0.005):
    """numpy brute force: True where a mesh point of a link (not the base) or of the object is inside the environment."""
    import trimesh

    from warp_kernels import eval_fk
    from wgp.transforms import pose_apply, pose_inv, pose_mul

    chain = chk.chain
    bq = eval_fk(chain, q).numpy().astype(np.float64)
    pts = {}
    for link, m in robot.collision_meshes.items():
        if link == robot.root_link:
            continue
        s, _ = trimesh.sample.sample_surface_even(m, max(100, int(m.area / spacing**2)), seed=0)
        pts[chain.link_index(link)] = np.vstack([m.vertices, s])
    hit = np.zeros(len(q), bool)

    def inside(p):  # (n, k, 3) -> (n,)
        d = np.abs(p[:, :, None, :] - centers[None, None]) - half[None, None]
        box = np.any(np.all(d < 0, axis=-1), axis=-1)
        return np.any(box | (p[..., 2] < plane_z), axis=1)

    for l, p in pts.items():
        hit |= inside(pose_apply(bq[:, l, None, :], p[None]))
    T_W_G = pose_mul(bq[:, chain.link_index(robot.tool_link)], np.array([*robot.tcp_offset, 0, 0, 0, 1.0]))
    T_W_O = pose_mul(T_W_G, pose_inv(T_O_G))
    hit |= inside(pose_apply(T_W_O[:, None, :], chk.object.points[None]))
    return hit


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=262144)
    ap.add_argument("--margin", type=float, default=None)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--mesh-n", type=int, default=8192)
    ap.add_argument("--ref-n", type=int, default=500)
    args = ap.parse_args()
    wp.config.quiet = True
    wp.init()

    from warp_kernels import cpu_thread_count
    from warp_kernels.sweep import check_collisions
    from wgp.collision import DEFAULT_MARGIN, CollisionChecker
    from wgp.robot import load_robot
    from wgp.scene import build_scene
    from wgp.transforms import matrix_to_quat, pose_inv

    margin = DEFAULT_MARGIN if args.margin is None else args.margin
    robot, scene = load_robot(), build_scene()
    chk = CollisionChecker(robot, scene, margin=margin)
    chain = chk.chain
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, threads {cpu_thread_count()}, "
          f"warp {wp.config.version}, device {chain.device}")
    print(f"model: {chk.sphere_count} spheres, margin {margin * 1000:.0f} mm, {len(chk.self_pairs)} self pairs, "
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

    def run(env, k, held=True):
        return check_collisions(chk.model, env, qw[:k], object=chk.object, object_mode=mode[:k] if held else None,
                                T_G_O=tgo[:k], body_q=body[:k])

    rate_robot = _median_rate(lambda: run(chk.env, n, held=False), n, args.repeats)
    rate_prim = _median_rate(lambda: run(chk.env, n), n, args.repeats)
    hits = run(chk.env, n).numpy()
    m = min(args.mesh_n, n)
    rate_mesh = _median_rate(lambda: run(chk.mesh_env, m), m, max(1, args.repeats // 2))
    hits_mesh = run(chk.mesh_env, m).numpy()
    print(f"primitive, robot only      : {rate_robot / 1e6:7.3f} M configs/s")
    print(f"primitive, robot + object  : {rate_prim / 1e6:7.3f} M configs/s  (free {np.mean(hits == 0):.1%}, n {n})")
    print(f"mesh SDF,  robot + object  : {rate_mesh / 1e6:7.3f} M configs/s  (n {m})  ratio primitive/mesh {rate_prim / rate_mesh:.1f}x")
    print(f"primitive vs mesh agreement (collides?): {np.mean((hits[:m] != 0) == (hits_mesh != 0)):.2%}")

    r = min(args.ref_n, n)
    sw = chk.sweep(q[:r, None].astype(np.float64), T_O_G=T_O_G, object_tol=0.0)
    ours = (sw.d_env[:, 0] < 0) | (sw.d_object_env[:, 0] < 0)
    c, h = scene.environment_boxes()
    t0 = time.perf_counter()
    ref = _reference(robot, chk, q[:r].astype(np.float64), np.tile(T_O_G, (r, 1)), c, h, scene.ground_z)
    rate_ref = r / (time.perf_counter() - t0)
    print(f"reference (numpy mesh points): {rate_ref:9.0f} configs/s  ratio primitive/reference {rate_prim / rate_ref:.0f}x")
    print(f"env agreement vs reference: {np.mean(ours == ref):.2%}  (spheres hit, reference free: {np.mean(ours & ~ref):.2%}; "
          f"reference hit, spheres free: {np.mean(~ours & ref):.2%}; n {r})")
    print(f"goal >= 1.0 M configs/s (primitive, robot + object): {'met' if rate_prim >= 1e6 else 'NOT met'}")


if __name__ == "__main__":
    main()
