"""Batched FK and Jacobian throughput: warp_kernels vs pytorch-kinematics on the same batches.

    python bench/kinematics.py [--batches 1000 16384] [--repeats 9]

Prints configurations per second for warp_kernels on the CPU (1 thread and all threads, and CUDA
when present) and pytorch-kinematics (torch CPU, all threads), and the ratios. The "user kernel" line
times a kernel that computes the tool pose in registers through the public building blocks
(`chain_functions(...).fk_tool`, one `wp.transform` written per row) against `eval_fk` on the same
batch and thread count (goal: >= 1.0x). Kernels are compiled before timing; numbers are medians.
"""

import argparse
import contextlib
import io
import sys
from pathlib import Path

import numpy as np
import torch
import warp as wp

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine_info, median_time  # noqa: E402

import pytorch_kinematics as pk  # noqa: E402
from warp_kernels import chain_functions, cpu_thread_count, eval_fk, eval_jacobian  # noqa: E402
from warp_kernels._launch import launch_batched  # noqa: E402
from wgp.robot import load_robot  # noqa: E402


def tool_pose_kernel(fns):
    """A user's kernel: the tool pose of each row, in registers."""

    @wp.kernel
    def tool_pose(q_in: wp.array2d[float], X_out: wp.array[wp.transform]):
        b = wp.tid()
        X_out[b] = fns.fk_tool(q_in[b])

    return tool_pose


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batches", type=int, nargs="+", default=[1000, 16384])
    parser.add_argument("--repeats", type=int, default=9)
    args = parser.parse_args()
    wp.config.quiet = True
    robot = load_robot()
    chain = robot.chain()
    with contextlib.redirect_stdout(io.StringIO()):  # its URDF parser prints unknown-attribute notes
        pk_chain = pk.build_serial_chain_from_urdf(robot.urdf_path.read_bytes(), robot.tool_link)
    tcp = torch.tensor([robot.tcp_offset])
    user_kernel = tool_pose_kernel(chain_functions(chain, robot.tool_link, robot.tcp_offset))
    threads = cpu_thread_count()
    print(machine_info())
    print(f"chain: {chain.link_count} links, {chain.dof} dof; warp CPU threads {threads}; torch threads {torch.get_num_threads()}")
    devices = ["cpu"] + [d.alias for d in wp.get_cuda_devices()]
    for batch in args.batches:
        q_np = np.random.default_rng(0).uniform(chain.q_lower, chain.q_upper, (batch, chain.dof)).astype(np.float32)
        q_t = torch.tensor(q_np)
        pk_fk = batch / median_time(lambda: pk_chain.forward_kinematics(q_t, end_only=False), repeats=args.repeats)
        pk_jac = batch / median_time(lambda: pk_chain.jacobian(q_t, locations=tcp), repeats=args.repeats)
        print(f"batch {batch:>6}  {'pytorch-kinematics (torch CPU)':<36}  FK {pk_fk / 1e6:7.3f} M/s   Jacobian {pk_jac / 1e6:7.3f} M/s")
        for device in devices:
            for th in ([1, threads] if device == "cpu" else [None]):
                chain_d = chain.on(device)
                q = wp.array(q_np, dtype=float, device=device)
                body_q = wp.empty((batch, chain.link_count), dtype=wp.transform, device=device)
                J = wp.empty((batch, 6, chain.dof), dtype=float, device=device)
                X = wp.empty(batch, dtype=wp.transform, device=device)

                def fk():
                    eval_fk(chain_d, q, body_q=body_q, threads=th)
                    wp.synchronize_device(device)

                def jac():
                    eval_jacobian(chain_d, q, robot.tool_link, robot.tcp_offset, J=J, X=X, threads=th)
                    wp.synchronize_device(device)

                def user():
                    launch_batched(user_kernel, batch, params=[], batched=[q, X], device=device, threads=th)
                    wp.synchronize_device(device)

                wk_fk = batch / median_time(fk, repeats=args.repeats)
                wk_jac = batch / median_time(jac, repeats=args.repeats)
                wk_user = batch / median_time(user, repeats=args.repeats)
                label = f"warp_kernels {device}" + (f" {th} thread{'s' if th > 1 else ''}" if th else "")
                print(
                    f"batch {batch:>6}  {label:<36}  FK {wk_fk / 1e6:7.3f} M/s   Jacobian {wk_jac / 1e6:7.3f} M/s"
                    f"   ratio vs pytorch-kinematics: FK {wk_fk / pk_fk:6.1f}x  Jacobian {wk_jac / pk_jac:6.1f}x"
                )
                print(f"batch {batch:>6}  {'user kernel (fk_tool) ' + label[13:]:<36}  tool pose {wk_user / 1e6:7.3f} M/s"
                      f"   ratio vs eval_fk: {wk_user / wk_fk:5.2f}x")


if __name__ == "__main__":
    main()
