"""The register-level building blocks (`chain_functions`) inside user kernels, against the launchers; the launchers'
device-resident contract (no host copies, caller-owned outputs, CUDA graphs); the README's snippet."""

import functools
import os
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import warp as wp

from conftest import random_q
from warp_kernels import (
    HIT_ROBOT_ENV,
    InputError,
    SphereModelData,
    chain_functions,
    check_collisions,
    eval_fk,
    eval_jacobian,
    sweep_collisions,
)
from wgp.collision import CollisionChecker
from wgp.scene import build_scene

REPO = Path(__file__).resolve().parents[1]
DOWN = np.array([0.0, 1.2, 0.0, -0.8, 0.0, 1.5, 0.785], np.float32)  # hand folded down into a pedestal
HIGH = np.array([0.0, -0.3, 0.0, -1.2, 0.0, 1.0, 0.785], np.float32)  # TCP at z ≈ 0.76 m, free


def assert_same_bits(actual, expected, what):
    assert actual.shape == expected.shape and actual.tobytes() == expected.tobytes(), (
        f"{what}: {np.count_nonzero(actual != expected)} entries differ, max |diff| {np.nanmax(np.abs(actual - expected))}")


@functools.cache
def _user_kernels(fns):
    """(kinematics, env_distances): a user's kernels on the building blocks; q from a row in place, in a `vec_q`
    and in a longer vector."""
    vec_long = wp.types.vector(length=fns.dof + 3, dtype=wp.float32)

    @wp.kernel
    def kinematics(
        q_in: wp.array2d[float],  # (batch, dof)
        # outputs
        X_row_out: wp.array[wp.transform],  # (batch,) fk_tool of the row
        X_vec_out: wp.array[wp.transform],  # (batch,) fk_tool of a vec_q
        X_long_out: wp.array[wp.transform],  # (batch,) fk_tool of a longer vector
        body_q_out: wp.array2d[wp.transform],  # (batch, link_count) fk_links of a vec_q
        X_J_out: wp.array[wp.transform],  # (batch,) the pose jacobian_tool returns
        J_out: wp.array3d[float],  # (batch, 6, dof)
    ):
        b = wp.tid()
        q = fns.vec_q()
        q_long = vec_long()
        for j in range(wp.static(fns.dof)):
            q[j] = q_in[b, j]
            q_long[j] = q_in[b, j]
        X_row_out[b] = fns.fk_tool(q_in[b])
        X_vec_out[b] = fns.fk_tool(q)
        X_long_out[b] = fns.fk_tool(q_long)
        fns.fk_links(q, body_q_out[b])
        X, J = fns.jacobian_tool(q)
        X_J_out[b] = X
        for r in range(6):
            for c in range(wp.static(fns.dof)):
                J_out[b, r, c] = J[r, c]

    @wp.kernel
    def env_distances(
        model: SphereModelData,
        env: Any,
        cutoff: float,
        stop_below: float,
        q_in: wp.array2d[float],  # (batch, dof)
        # outputs
        d_out: wp.array[float],  # (batch,) m
        link_out: wp.array[wp.int32],  # (batch,)
    ):
        b = wp.tid()
        d, link = fns.env_distance(model, env, q_in[b], cutoff, stop_below)
        d_out[b] = d
        link_out[b] = link

    return kinematics, env_distances


@wp.kernel
def _tool_of_links(body_q: wp.array2d[wp.transform], tool: int, X_L_G: wp.transform, X_out: wp.array[wp.transform]):
    b = wp.tid()
    X_out[b] = body_q[b, tool] * X_L_G


def test_user_kernel_equals_eval_fk_and_eval_jacobian_bit_for_bit(device, robot, chain):
    fns = chain_functions(chain, robot.tool_link, robot.tcp_offset)
    n = 500
    q = wp.array(random_q(chain, n, seed=11), dtype=float, device=device)
    nan_pose = wp.transform(wp.vec3(np.nan), wp.quat(np.nan, np.nan, np.nan, np.nan))
    outs = [wp.full(n, nan_pose, dtype=wp.transform, device=device) for _ in range(3)]
    body_q = wp.full((n, chain.link_count), nan_pose, dtype=wp.transform, device=device)
    X_J = wp.full(n, nan_pose, dtype=wp.transform, device=device)
    J = wp.full((n, 6, chain.dof), np.nan, dtype=float, device=device)
    wp.launch(_user_kernels(fns)[0], dim=n, inputs=[q], outputs=[*outs, body_q, X_J, J], device=device)

    body_ref = eval_fk(chain, q, device=device)
    J_ref, X_J_ref = eval_jacobian(chain, q, robot.tool_link, robot.tcp_offset, device=device)
    X_ref = wp.empty(n, dtype=wp.transform, device=device)
    X_L_G = wp.transform(wp.vec3(*robot.tcp_offset), wp.quat_identity())
    wp.launch(_tool_of_links, dim=n, inputs=[body_ref, chain.link_index(robot.tool_link), X_L_G, X_ref], device=device)
    for what, X in zip(("fk_tool of a row", "fk_tool of a vec_q", "fk_tool of a longer vector"), outs):
        assert_same_bits(X.numpy(), X_ref.numpy(), f"{what} vs eval_fk's tool link * offset")
    assert_same_bits(X_J.numpy(), X_ref.numpy(), "jacobian_tool's pose vs eval_fk")
    assert_same_bits(X_J_ref.numpy(), X_ref.numpy(), "eval_jacobian's pose vs eval_fk")
    assert_same_bits(body_q.numpy(), body_ref.numpy(), "fk_links vs eval_fk")
    assert_same_bits(J.numpy(), J_ref.numpy(), "jacobian_tool vs eval_jacobian")


@pytest.mark.parametrize("mesh", [False, True], ids=["boxes", "mesh"])
def test_env_distance_of_one_configuration_equals_the_sweep_and_check_collisions(device, robot, mesh):
    checker = CollisionChecker(robot, build_scene(), device=device)
    model, env = checker.model, (checker.mesh_env if mesh else checker.env)
    fns = chain_functions(checker.chain)
    q_np = np.vstack([DOWN, HIGH, random_q(checker.chain, 300, seed=12)])
    q = wp.array(q_np, dtype=float, device=device)
    n, clearance = q_np.shape[0], 0.0

    def distances(stop_below):
        d = wp.full(n, np.nan, dtype=float, device=device)
        link = wp.full(n, -7, dtype=wp.int32, device=device)
        wp.launch(_user_kernels(fns)[1], dim=n, inputs=[model.data, env.data, env.max_cutoff, stop_below, q],
                  outputs=[d, link], device=device)
        return d.numpy(), link.numpy()

    d, link = distances(-np.inf)
    d_env = sweep_collisions(model, env, q_np[:, None], device=device).numpy().d_env[:, 0]
    assert_same_bits(d, d_env, "env_distance vs sweep_collisions' d_env")
    assert d[0] < -0.02 < 0.05 < d[1], "DOWN is inside a pedestal, HIGH is clear"
    below = d < env.max_cutoff
    assert np.all(model.link_env[link[below]] == 1) and np.all(link[~below] == -1), "link: an environment-flagged link, -1 if clear"

    d_stop, _ = distances(clearance)  # early exit below the clearance
    np.testing.assert_array_equal(d_stop < clearance, d < clearance)
    np.testing.assert_array_equal(d_stop[d >= clearance], d[d >= clearance])
    hit = check_collisions(model, env, q, clearance=clearance, device=device).numpy()
    np.testing.assert_array_equal(hit == HIT_ROBOT_ENV, d < clearance, err_msg="check_collisions' robot ↔ environment hits")
    assert 0 < np.count_nonzero(d < clearance) < n, "the batch has free and colliding configurations"


def test_launchers_never_copy_device_inputs_to_the_host(device, robot, chain, monkeypatch):
    q = wp.array(random_q(chain, 64, seed=13), dtype=float, device=device)
    body_q = wp.empty((64, chain.link_count), dtype=wp.transform, device=device)
    J = wp.empty((64, 6, chain.dof), dtype=float, device=device)
    X = wp.empty(64, dtype=wp.transform, device=device)

    def no_host_copy(self, *args, **kwargs):
        raise AssertionError("a launcher called .numpy() on a wp.array")

    monkeypatch.setattr(wp.array, "numpy", no_host_copy)
    outs = [eval_fk(chain, q, device=device), eval_fk(chain, q, device=device, body_q=body_q),
            *eval_jacobian(chain, q, robot.tool_link, robot.tcp_offset, device=device),
            *eval_jacobian(chain, q, robot.tool_link, robot.tcp_offset, device=device, J=J, X=X)]
    monkeypatch.undo()
    assert all(isinstance(a, wp.array) and a.device == wp.get_device(device) for a in outs)


def test_caller_owned_outputs_are_filled_and_returned(device, robot, chain):
    q = random_q(chain, 100, seed=14)
    nan_pose = wp.transform(wp.vec3(np.nan), wp.quat(np.nan, np.nan, np.nan, np.nan))
    body_q = wp.full((100, chain.link_count), nan_pose, dtype=wp.transform, device=device)
    J = wp.full((100, 6, chain.dof), np.nan, dtype=float, device=device)
    assert eval_fk(chain, q, device=device, body_q=body_q) is body_q
    assert_same_bits(body_q.numpy(), eval_fk(chain, q, device=device).numpy(), "caller-owned body_q")
    X = wp.full(100, nan_pose, dtype=wp.transform, device=device)
    J_out, X_out = eval_jacobian(chain, q, robot.tool_link, robot.tcp_offset, device=device, J=J, X=X)
    assert J_out is J and X_out is X
    J_ref, X_ref = eval_jacobian(chain, q, robot.tool_link, robot.tcp_offset, device=device)
    assert_same_bits(J.numpy(), J_ref.numpy(), "caller-owned J")
    assert_same_bits(X.numpy(), X_ref.numpy(), "caller-owned X")


@pytest.mark.parametrize(
    "launcher, name, bad, problem",
    [
        ("fk", "body_q", lambda L, d: wp.empty((3, L), dtype=wp.transform), r"a transformf wp.array of shape \(3, 13\) on cpu"),
        ("fk", "body_q", lambda L, d: wp.empty((2, L), dtype=wp.vec3), r"a vec3f wp.array of shape \(2, 13\) on cpu"),
        ("fk", "body_q", lambda L, d: np.zeros((2, L, 7), np.float32), "ndarray"),
        ("jacobian", "J", lambda L, d: wp.empty((2, 6, d), dtype=wp.float64), r"a float64 wp.array of shape \(2, 6, 7\) on cpu"),
        ("jacobian", "X", lambda L, d: wp.empty((2, 1), dtype=wp.transform), r"a transformf wp.array of shape \(2, 1\) on cpu"),
    ],
)
def test_wrong_outputs_are_rejected_in_the_validation_format(robot, chain, launcher, name, bad, problem):
    dtype, shape = {"J": ("float32", r"\(2, 6, 7\)"), "X": ("transformf", r"\(2,\)"), "body_q": ("transformf", r"\(2, 13\)")}[name]
    message = rf"^{name} must be a {dtype} wp.array of shape {shape} on cpu, got {problem}$"
    q = np.zeros((2, chain.dof), np.float32)
    with pytest.raises(InputError, match=message):
        if launcher == "fk":
            eval_fk(chain, q, body_q=bad(chain.link_count, chain.dof))
        else:
            eval_jacobian(chain, q, robot.tool_link, **{name: bad(chain.link_count, chain.dof)})


def test_bad_tools_are_clear_errors(chain):
    with pytest.raises(InputError, match=r"^link must be one of panda_link0, .*, got 'tcp' \(unknown link\)$"):
        chain_functions(chain, "tcp")
    with pytest.raises(InputError, match=r"^link must be a link name or an index in \[0, 13\), got 13$"):
        chain_functions(chain, 13)
    with pytest.raises(InputError, match=r"^tool_offset must have unit quaternions .*, got norm 2.000000 at \[0\]$"):
        chain_functions(chain, 9, (0, 0, 0.1, 0, 0, 0, 2))
    with pytest.raises(InputError, match=r"^tool_offset must be 3 finite numbers \(m\), got \[0.0, nan, 0.0\]$"):
        chain_functions(chain, 9, (0, np.nan, 0))
    with pytest.raises(InputError, match=r"^offset must be 3 finite numbers \(m\), got \[1.0, 2.0\]$"):
        eval_jacobian(chain, np.zeros(7), 9, (1.0, 2.0))


def test_functions_are_built_once_per_chain_structure_and_tool(robot, chain):
    fns = chain_functions(chain, robot.tool_link, robot.tcp_offset)
    assert chain_functions(chain, chain.link_index(robot.tool_link), np.array(robot.tcp_offset)) is fns
    assert chain_functions(chain.on("cpu"), robot.tool_link, robot.tcp_offset) is fns
    assert chain_functions(chain, robot.tool_link) is not fns
    assert (fns.dof, fns.link_count, fns.tool_link) == (chain.dof, chain.link_count, chain.link_index(robot.tool_link))


@pytest.mark.skipif(not wp.is_cuda_available(), reason="CUDA graph capture needs a CUDA device; this machine has none")
def test_launchers_can_be_captured_in_a_cuda_graph(robot, chain):
    device = "cuda:0"
    q = wp.array(random_q(chain, 256, seed=15), dtype=float, device=device)
    body_q = wp.empty((256, chain.link_count), dtype=wp.transform, device=device)
    J = wp.empty((256, 6, chain.dof), dtype=float, device=device)
    X = wp.empty(256, dtype=wp.transform, device=device)

    def launch():
        eval_fk(chain, q, device=device, body_q=body_q)
        eval_jacobian(chain, q, robot.tool_link, robot.tcp_offset, device=device, J=J, X=X)

    launch()  # loads the modules and copies the chain before the capture
    expected = body_q.numpy(), J.numpy(), X.numpy()
    for a in (body_q, X):
        a.fill_(wp.transform(wp.vec3(np.nan), wp.quat(np.nan, np.nan, np.nan, np.nan)))
    J.fill_(np.nan)
    with wp.ScopedCapture(device) as capture:
        launch()
    wp.capture_launch(capture.graph)
    for what, a, e in zip(("body_q", "J", "X"), (body_q, J, X), expected):
        assert_same_bits(a.numpy(), e, f"graph replay: {what}")


def test_readme_snippet_runs(tmp_path):
    readme = (REPO / "README.md").read_text()
    section = readme.split("## Using the kernels from another Warp project", 1)[1].split("\n## ", 1)[0]
    snippets = re.findall(r"```python\n(.*?)```", section, flags=re.S)
    assert len(snippets) == 1, "the section has one python snippet"
    script = tmp_path / "snippet.py"
    script.write_text(snippets[0])
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (str(REPO), os.environ.get("PYTHONPATH", "")) if p)}
    r = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600, check=False)
    assert r.returncode == 0, f"the README snippet failed:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
