"""Write your own Warp kernel on warp_kernels' register-level building blocks: a collision-free configuration sampler.

Run it from the repository root::

    python examples/custom_kernel.py                          # 20,000 samples of the Panda, keeps the free ones
    python examples/custom_kernel.py --count 100000 --seed 3  # more samples, another stream
    python examples/custom_kernel.py --test --out /tmp/ck     # headless self-check (run by tests/test_examples.py)

The tutorial, step by step:

1. A chain, its collision spheres and an environment. `wgp.collision.CollisionChecker(robot, scene)` holds
   the Panda's `KinematicChain`, its `SphereModel` (spheres on the links, with the links to check
   against the environment flagged) and the scene's pedestals, table and ground as a `BoxEnvironment`.
   Another project builds the same from plain arrays: `KinematicChain.from_arrays`,
   `SphereModel.from_arrays`, `BoxEnvironment.from_boxes`.
2. The building blocks. `fns = wk.chain_functions(chain, tool_link, tool_offset)` generates `@wp.func`s with
   the chain compiled in. `fns.fk_tool(q)` is the tool pose. `fns.env_distance(model, env, q, cutoff,
   stop_below)` is the signed distance (m) from the spheres of one configuration to the environment.
   It stops as soon as the distance is below `stop_below`. `q` is a `fns.vec_q` (or any indexable with
   dof entries). Link poses stay in registers: the kernel needs no scratch array.
3. The kernel (`make_kernels`). It runs one thread per sample. Each thread draws q uniformly within
   the joint limits (`chain.data.q_lower` / `q_upper`, `wp.rand_init(seed, i)`). It computes the
   distance and, if the configuration is free, reserves an output slot with `wp.atomic_add` and writes
   q, its sample index and its tool pose there. Kernels that call `fns` are defined inside a function
   of `fns`, so each chain gets its own compiled kernel.
4. The launch: `wp.launch(sample_free, dim=count, inputs=[chain.data, model.data, env.data, ...])`.
   Struct arguments pass as `.data`.

`--test` checks the kernel against the library's launchers. It draws every sample again into an
array and runs `check_collisions` on it. The kept samples must be exactly those with no robot ↔
environment hit (`HIT_ROBOT_ENV`, checked first; self-collisions are not this sampler's business).
The kept tool poses must equal `eval_fk`'s tool link poses times the TCP offset. With `--out` the kept
configurations are saved to OUT/free_q.npy.
"""

import argparse
import sys
from pathlib import Path

import numpy as np
import warp as wp

wp.config.log_level = wp.LOG_WARNING  # no banner or kernel-cache lines (on a machine without CUDA, Warp itself still prints one no-driver line)
import warp_kernels as wk  # noqa: E402
from wgp.collision import CollisionChecker  # noqa: E402
from wgp.robot import load_robot  # noqa: E402
from wgp.scene import build_scene  # noqa: E402
from wgp.transforms import quat_to_matrix  # noqa: E402

CLEARANCE = 0.0  # m: keep configurations whose spheres are at least this far from the environment


def make_kernels(fns: wk.ChainFunctions):
    """(sample_free, draw_all): the sampler and a kernel that writes every sample it draws (for the check)."""

    @wp.func
    def draw(chain: wk.ChainData, seed: int, i: int):
        """Sample i: joint positions uniform within the limits (rad), in registers."""
        state = wp.rand_init(seed, i)
        q = fns.vec_q()
        for j in range(wp.static(fns.dof)):
            q[j] = chain.q_lower[j] + (chain.q_upper[j] - chain.q_lower[j]) * wp.randf(state)
        return q

    @wp.kernel
    def sample_free(
        chain: wk.ChainData,
        model: wk.SphereModelData,
        env: wk.BoxEnvData,
        seed: int,
        clearance: float,  # m
        cutoff: float,  # m, distance saturation (> clearance)
        # outputs
        count_out: wp.array[wp.int32],  # (1,) configurations kept
        index_out: wp.array[wp.int32],  # (count,) sample index of each kept configuration
        q_out: wp.array2d[float],  # (count, dof) kept configurations, rad
        X_out: wp.array[wp.transform],  # (count,) their tool poses
    ):
        i = wp.tid()
        q = draw(chain, seed, i)
        d, _link = fns.env_distance(model, env, q, cutoff, clearance)  # returns as soon as d < clearance
        if d < clearance:
            return
        k = wp.atomic_add(count_out, 0, 1)
        index_out[k] = i
        for j in range(wp.static(fns.dof)):
            q_out[k, j] = q[j]
        X_out[k] = fns.fk_tool(q)

    @wp.kernel
    def draw_all(chain: wk.ChainData, seed: int, q_out: wp.array2d[float]):
        i = wp.tid()
        q = draw(chain, seed, i)
        for j in range(wp.static(fns.dof)):
            q_out[i, j] = q[j]

    return sample_free, draw_all


def sample(checker: CollisionChecker, fns: wk.ChainFunctions, count: int, seed: int):
    """(sample indices, configurations (k, dof), tool poses (k, 7)) of the free samples among `count`, by index."""
    chain, model, env = checker.chain, checker.model, checker.env
    sample_free, _ = make_kernels(fns)
    n_kept = wp.zeros(1, dtype=wp.int32, device=chain.device)
    index = wp.empty(count, dtype=wp.int32, device=chain.device)
    q = wp.empty((count, chain.dof), dtype=float, device=chain.device)
    X = wp.empty(count, dtype=wp.transform, device=chain.device)
    wp.launch(sample_free, dim=count, inputs=[chain.data, model.data, env.data, seed, CLEARANCE, env.max_cutoff],
              outputs=[n_kept, index, q, X], device=chain.device)
    k = int(n_kept.numpy()[0])
    order = np.argsort(index.numpy()[:k])  # threads fill the slots in any order
    return index.numpy()[:k][order], q.numpy()[:k][order], X.numpy()[:k][order]


def _self_check(checker, fns, count, seed, index, q, X) -> None:
    chain = checker.chain
    _, draw_all = make_kernels(fns)
    q_all = wp.empty((count, chain.dof), dtype=float, device=chain.device)
    wp.launch(draw_all, dim=count, inputs=[chain.data, seed], outputs=[q_all], device=chain.device)
    hit = wk.check_collisions(checker.model, checker.env, q_all, clearance=CLEARANCE).numpy()
    expected = np.flatnonzero(hit != wk.HIT_ROBOT_ENV)
    assert 0 < len(expected) < count, "the samples have free and colliding configurations"
    np.testing.assert_array_equal(index, expected, err_msg="kept samples vs check_collisions")
    np.testing.assert_array_equal(q, q_all.numpy()[expected], err_msg="kept configurations vs the draws")
    hand = wk.eval_fk(chain, q).numpy()[:, fns.tool_link]
    tcp = hand[:, :3] + np.einsum("bij,j->bi", quat_to_matrix(hand[:, 3:]), fns.tool_offset[:3])
    np.testing.assert_allclose(X[:, :3], tcp, atol=1e-6, err_msg="tool positions vs eval_fk")
    np.testing.assert_allclose(X[:, 3:], hand[:, 3:], atol=1e-6, err_msg="tool orientations vs eval_fk")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=20_000, help="samples to draw")
    parser.add_argument("--seed", type=int, default=0, help="random stream")
    parser.add_argument("--out", type=Path, default=None, help="folder for free_q.npy (default: not saved)")
    parser.add_argument("--test", action="store_true", help="assert against check_collisions and eval_fk")
    args = parser.parse_args(argv)

    robot = load_robot()
    checker = CollisionChecker(robot, build_scene(), device="cpu")
    fns = wk.chain_functions(checker.chain, robot.tool_link, robot.tcp_offset)
    index, q, X = sample(checker, fns, args.count, args.seed)
    print(f"kept {len(index)} of {args.count} samples ({len(index) / args.count:.1%}) clear of the environment")
    print("first tool positions (m):", np.round(X[:3, :3].astype(np.float64), 3).tolist())
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        np.save(args.out / "free_q.npy", q)
        print(f"saved {args.out / 'free_q.npy'}")
    if args.test:
        _self_check(checker, fns, args.count, args.seed, index, q, X)
        print("test passed")
    return index, q, X


if __name__ == "__main__":
    main(sys.argv[1:])
