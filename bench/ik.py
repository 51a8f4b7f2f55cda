"""Benchmark: `warp_kernels.ik` vs `newton.ik.IKSolver` (LM, analytic Jacobian) vs pytorch-kinematics `PseudoInverseIK`.

All solvers get the same random reachable TCP targets (FK of uniform random q within limits), the same
seeds and the same iteration budget; every solver's answer is re-checked here with pytorch-kinematics
FK (float64) at 1 mm / 1° and within the joint limits. Times are medians over repeats, after a warm-up
run (which compiles Warp kernels). Then path tracking: 10 cm straight top-down approaches.

    /work/venv/bin/python bench/ik.py            # a few minutes on a 2-core CPU
    /work/venv/bin/python bench/ik.py --quick    # smaller batches
"""

import argparse
import contextlib
import math
import os
import platform
import sys
import time

import numpy as np
import torch
import warp as wp

wp.config.quiet = True

from warp_kernels import IKConfig, cpu_thread_count, eval_fk, solve_ik, solve_ik_path  # noqa: E402
from wgp.robot import load_robot  # noqa: E402
from wgp.transforms import pose_apply, quat_from_axis_angle, quat_mul  # noqa: E402

POS_TOL = 1e-3  # m
ROT_TOL = math.radians(1.0)  # rad
LIMIT_SLACK = 1e-4  # rad, allowed limit overshoot of a solver without hard limits


def machine_info() -> str:
    cpu = platform.processor() or "?"
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    import newton

    from importlib.metadata import version

    vers = f"warp {wp.__version__}, newton {newton.__version__}, torch {torch.__version__}, pytorch-kinematics {version('pytorch-kinematics')}"
    return f"{cpu}; {os.cpu_count()} logical CPUs, {cpu_thread_count()} used by warp_kernels; torch threads {torch.get_num_threads()}; {vers}; python {platform.python_version()}"


def median_time(fn, repeats: int):
    fn()  # warm-up / compile
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times)), out


class Checker:
    """pytorch-kinematics FK check of TCP errors and limits, the same for every solver."""

    def __init__(self, robot, chain):
        import pytorch_kinematics as pk

        self.pk_chain = pk.build_serial_chain_from_urdf(robot.urdf_path.read_bytes(), robot.tool_link).to(dtype=torch.float64)
        self.offset = np.array(robot.tcp_offset)
        self.lo, self.hi = chain.q_lower.astype(np.float64), chain.q_upper.astype(np.float64)

    def errors(self, q, targets):
        M = self.pk_chain.forward_kinematics(torch.tensor(np.asarray(q, dtype=np.float64))).get_matrix().numpy()
        p = M[:, :3, 3] + M[:, :3, :3] @ self.offset
        x, y, z, w = targets[:, 3:].T
        R = np.stack(
            [
                np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
                np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
                np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
            ],
            -2,
        )
        cos = np.clip((np.einsum("nij,nij->n", M[:, :3, :3], R) - 1.0) / 2.0, -1.0, 1.0)
        return np.linalg.norm(p - targets[:, :3], axis=1), np.arccos(cos)

    def success(self, q, targets):
        q = np.asarray(q, dtype=np.float64)
        pe, re = self.errors(q, targets)
        inside = np.all((q >= self.lo - LIMIT_SLACK) & (q <= self.hi + LIMIT_SLACK), axis=1)
        return (pe <= POS_TOL) & (re <= ROT_TOL) & inside, inside


def tcp_targets(robot, chain, q):
    hand = eval_fk(chain, q.astype(np.float32)).numpy()[:, chain.link_index(robot.tool_link)].astype(np.float64)
    return np.concatenate([pose_apply(hand, np.array(robot.tcp_offset)), hand[:, 3:]], axis=1)


def shared_seeds(chain, count: int, rng) -> np.ndarray:
    """(count, dof): the mid-range configuration, then uniform in the central 80 % of each range."""
    mid = 0.5 * (chain.q_lower + chain.q_upper)
    span = chain.q_upper - chain.q_lower
    rest = mid + 0.8 * (rng.random((count - 1, chain.dof)) - 0.5) * span
    return np.concatenate([mid[None], rest]).astype(np.float32)


# ------------------------------------------------------------------------------------------------ solvers


@contextlib.contextmanager
def _quiet_fds():
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 1)
        os.dup2(null, 2)
        yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, null):
            os.close(fd)


def run_ours(robot, chain, targets, seeds, iters, threads=None):
    """Given seeds (shared), no generated ones, `iters` LM iterations per seed; early exit per problem."""
    n = targets.shape[0]
    cfg = IKConfig(max_iters=iters, seed_count=0)
    seeds_b = np.broadcast_to(seeds, (n, *seeds.shape))
    r = solve_ik(chain, targets, link=robot.tool_link, offset=robot.tcp_offset, seeds=seeds_b, config=cfg, threads=threads)
    return r.q.numpy()


def run_ours_default(robot, chain, targets, threads=None):
    r = solve_ik(chain, targets, link=robot.tool_link, offset=robot.tcp_offset, threads=threads)
    return r.q.numpy(), r


class NewtonIK:
    """newton.ik.IKSolver, LM with the analytic Jacobian, position + rotation + joint-limit objectives.

    Multi-seed: every (problem, seed) pair is its own IK problem (what IKSolver's samplers do internally);
    the lowest-cost one per problem is kept. All seeds run the full iteration budget (no early exit).
    """

    def __init__(self, robot, chain):
        import newton

        self.newton = newton
        builder = newton.ModelBuilder()
        with _quiet_fds():  # the URDF importer prints one line per unknown <dynamics> attribute
            builder.add_urdf(str(robot.urdf_path), floating=False, hide_visuals=True, enable_self_collisions=False)
        self.model = builder.finalize(device="cpu")
        labels = list(self.model.body_label)
        self.link = next(i for i, name in enumerate(labels) if name.split("/")[-1] == robot.tool_link)
        self.coords = self.model.joint_coord_count
        self.offset = wp.vec3(*robot.tcp_offset)
        self.dof = chain.dof
        self._solvers = {}

    def _solver(self, n):
        if n not in self._solvers:
            ik = self.newton.ik
            pos = ik.IKObjectivePosition(link_index=self.link, link_offset=self.offset, target_positions=wp.zeros(n, dtype=wp.vec3, device="cpu"))
            rot = ik.IKObjectiveRotation(
                link_index=self.link, link_offset_rotation=wp.quat_identity(), target_rotations=wp.zeros(n, dtype=wp.vec4, device="cpu")
            )
            lim = ik.IKObjectiveJointLimit(joint_limit_lower=self.model.joint_limit_lower, joint_limit_upper=self.model.joint_limit_upper)
            solver = ik.IKSolver(
                model=self.model, n_problems=n, objectives=[pos, rot, lim], optimizer="lm", jacobian_mode="analytic", lambda_initial=0.1
            )
            self._solvers[n] = (solver, pos, rot)
        return self._solvers[n]

    def solve(self, targets, seeds, iters):
        n, s = targets.shape[0], seeds.shape[0]
        solver, pos, rot = self._solver(n * s)
        tg = np.repeat(targets, s, axis=0).astype(np.float32)
        pos.set_target_positions(wp.array(tg[:, :3], dtype=wp.vec3, device="cpu"))
        rot.set_target_rotations(wp.array(tg[:, 3:], dtype=wp.vec4, device="cpu"))
        q0 = np.zeros((n * s, self.coords), dtype=np.float32)
        q0[:, : self.dof] = np.tile(seeds, (n, 1))
        q0[:, self.dof :] = 0.04  # fingers open (they do not move the hand)
        q_in = wp.array(q0, dtype=wp.float32, device="cpu")
        q_out = wp.empty_like(q_in)
        solver.step(q_in, q_out, iterations=iters)
        q = q_out.numpy()[:, : self.dof].reshape(n, s, self.dof)
        if s == 1:
            return q[:, 0]
        return q  # (n, s, dof): the caller picks per problem


class PkIK:
    """pytorch-kinematics PseudoInverseIK; `retry_configs` are shared by all problems."""

    def __init__(self, robot, chain):
        import pytorch_kinematics as pk

        self.pk = pk
        self.chain = pk.build_serial_chain_from_urdf(robot.urdf_path.read_bytes(), "panda_hand_tcp")  # TCP = hand + 0.1034 m
        self.limits = torch.tensor(np.stack([chain.q_lower, chain.q_upper], 1))

    def solve(self, targets, seeds, iters):
        ik = self.pk.PseudoInverseIK(
            self.chain,
            retry_configs=torch.tensor(seeds),
            joint_limits=self.limits,
            max_iterations=iters,
            pos_tolerance=POS_TOL,
            rot_tolerance=ROT_TOL,
            early_stopping_any_converged=True,
        )
        t = torch.tensor(targets, dtype=torch.float32)
        tf = self.pk.Transform3d(pos=t[:, :3], rot=t[:, [6, 3, 4, 5]])  # w-first
        sol = ik.solve(tf)
        err = sol.err_pos + sol.err_rot  # (n, retries)
        best = torch.argmin(torch.where(sol.converged, err - 1e3, err), dim=1)
        return sol.solutions[torch.arange(len(best)), best].numpy()


def best_of(checker, q_ns, targets):
    """(n, s, dof) candidates -> the one per problem with the lowest TCP error (pos m + rot rad * 0.1 m)."""
    n, s, dof = q_ns.shape
    pe, re = checker.errors(q_ns.reshape(n * s, dof), np.repeat(targets, s, axis=0))
    lo, hi = checker.lo, checker.hi
    inside = np.all((q_ns >= lo - LIMIT_SLACK) & (q_ns <= hi + LIMIT_SLACK), axis=2).reshape(n * s)
    cost = (pe + 0.1 * re + 10.0 * ~inside).reshape(n, s)
    return q_ns[np.arange(n), np.argmin(cost, axis=1)]


# ------------------------------------------------------------------------------------------------ paths


def approach_paths(robot, chain, n, samples, rng):
    """Top-down approaches: TCP pointing down (tool +Z = world -Z), random yaw, from 10 cm above to the grasp."""
    goal = np.stack([rng.uniform(0.3, 0.65, n), rng.uniform(-0.4, 0.4, n), rng.uniform(0.05, 0.35, n)], 1)
    down = np.array([1.0, 0.0, 0.0, 0.0])  # 180° about X: tool Z -> world -Z
    yaw = quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), rng.uniform(-math.pi / 2, math.pi / 2, n))
    rot = quat_mul(yaw, np.broadcast_to(down, (n, 4)))
    t = np.linspace(0.0, 1.0, samples)
    paths = np.empty((n, samples, 7))
    paths[:, :, :3] = goal[:, None, :] + np.array([0.0, 0.0, 0.10]) * (1.0 - t)[None, :, None]
    paths[:, :, 3:] = rot[:, None, :]
    return paths


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smaller batches and fewer repeats")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument(
        "--torch-threads", type=int, default=1,
        help="torch intra-op threads for pytorch-kinematics (1: OpenMP spin-waiting on a busy 2-core box is ~10x slower)",
    )
    args = ap.parse_args()
    torch.set_num_threads(args.torch_threads)
    n_big = 20000 if args.quick else 50000
    n_cmp = 400 if args.quick else 1000
    repeats = 1 if args.quick else args.repeats

    robot = load_robot()
    chain = robot.chain()
    rng = np.random.default_rng(0)
    print(f"machine: {machine_info()}")
    print(f"targets: TCP poses of uniform random q within limits; success = pk FK error <= 1 mm and <= 1 deg, within limits (+{LIMIT_SLACK} rad)")
    checker = Checker(robot, chain)

    q_true = rng.uniform(chain.q_lower, chain.q_upper, (n_big, chain.dof))
    targets_big = tcp_targets(robot, chain, q_true)
    targets = targets_big[:n_cmp]

    c0 = time.process_time()
    t, (q, r) = median_time(lambda: run_ours_default(robot, chain, targets_big), repeats)
    cpu_per_run = (time.process_time() - c0) / (repeats + 1)
    ok, _ = checker.success(q, targets_big)
    ours_default = n_big / t
    it = r.iters.numpy()
    print(
        f"warp_kernels.ik default ({IKConfig().seed_count} seeds x {IKConfig().max_iters} it, early exit), {cpu_thread_count()} threads: "
        f"{n_big} problems, {ours_default:,.0f} problems/s, success {100 * ok.mean():.3f} % "
        f"(kernel says {100 * r.success.numpy().mean():.3f} %), mean iterations {it.mean():.1f}, mean seeds {r.seeds_tried.numpy().mean():.2f}"
    )
    print(
        f"  CPU time {cpu_per_run:.2f} s per run of {n_big}: {n_big / cpu_per_run:,.0f} problems per CPU-second, "
        f"i.e. {cpu_thread_count() * n_big / cpu_per_run:,.0f} problems/s on {cpu_thread_count()} idle cores "
        f"(load average now {os.getloadavg()[0]:.1f}: other processes share these cores)"
    )
    t1, (q1, _) = median_time(lambda: run_ours_default(robot, chain, targets_big[: n_big // 4], threads=1), repeats)
    print(f"warp_kernels.ik default, 1 thread: {n_big // 4 / t1:,.0f} problems/s")

    newton_ik = NewtonIK(robot, chain)
    pk_ik = PkIK(robot, chain)
    for seeds_n, iters in ((1, 30), (8, 16)):
        seeds = shared_seeds(chain, seeds_n, np.random.default_rng(1))
        rows = {}
        t, q = median_time(lambda: run_ours(robot, chain, targets_big, seeds, iters), repeats)
        rows["warp_kernels.ik"] = (n_big / t, checker.success(q, targets_big)[0].mean(), n_big)
        n_newton = n_cmp if seeds_n == 1 else n_cmp // 2

        def newton_run(n=n_newton):
            q = newton_ik.solve(targets[:n], seeds, iters)
            return q if q.ndim == 2 else best_of(checker, q, targets[:n])

        t, q = median_time(newton_run, repeats)
        rows["newton.ik LM analytic"] = (n_newton / t, checker.success(q, targets[:n_newton])[0].mean(), n_newton)
        n_pk = n_cmp // 2
        t, q = median_time(lambda: pk_ik.solve(targets[:n_pk], seeds, iters), repeats)
        rows["pytorch-kinematics PseudoInverseIK"] = (n_pk / t, checker.success(q, targets[:n_pk])[0].mean(), n_pk)
        ref = rows["warp_kernels.ik"][0]
        print(f"--- same shared seeds: {seeds_n} seed(s) (mid-range first), {iters} iterations per seed")
        for name, (rate, succ, n) in rows.items():
            ratio = "" if name == "warp_kernels.ik" else f"  warp_kernels.ik is {ref / rate:,.1f}x faster"
            print(f"{name:38s} {n:7d} problems {rate:12,.0f} problems/s  success {100 * succ:7.3f} %{ratio}")
    print(f"(warp_kernels.ik default config vs newton 8 seeds: {ours_default / rows['newton.ik LM analytic'][0]:,.1f}x)")

    samples = 11
    n_paths = 2000 if args.quick else 10000
    paths = approach_paths(robot, chain, n_paths, samples, np.random.default_rng(2))
    res_holder = {}

    def path_run():
        res_holder["r"] = solve_ik_path(chain, paths, link=robot.tool_link, offset=robot.tcp_offset)
        return res_holder["r"].path_success.numpy()

    t, ok = median_time(path_run, repeats)
    r = res_holder["r"]
    q = r.q.numpy().reshape(-1, chain.dof)
    sample_ok, _ = checker.success(q, paths.reshape(-1, 7))
    print(
        f"path tracking: {n_paths} top-down 10 cm approaches x {samples} samples (1 cm steps), warm-started: "
        f"{n_paths * samples / t:,.0f} samples/s ({n_paths / t:,.0f} paths/s), path success {100 * ok.mean():.2f} %, "
        f"samples within tolerance (pk check) {100 * sample_ok.mean():.2f} %, median max joint jump {np.median(r.max_jump.numpy()):.4f} rad"
    )


if __name__ == "__main__":
    main()
