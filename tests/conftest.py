"""Shared test fixtures: every kernel test runs on every available Warp device; the Panda chain and its
pytorch-kinematics reference (for the FK, Jacobian and IK tests)."""

import contextlib
import os

# On pytest-xdist workers (pyproject's addopts), each worker's torch and warp_kernels CPU launches get its share of
# the cores (as wgp.parallel shares the kernel threads among its pool workers), so that the workers' threads do not
# fight over the same cores.
# Set before anything imports torch; the tests' subprocesses inherit it.
if int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")) > 1:
    from warp_kernels._launch import cpu_thread_count

    _share = str(max(1, cpu_thread_count() // int(os.environ["PYTEST_XDIST_WORKER_COUNT"])))
    os.environ.setdefault("OMP_NUM_THREADS", _share)
    os.environ.setdefault("WARP_KERNELS_THREADS", _share)

# The suite fits the robot's link geometry itself, once a run, into a folder of its own instead of reading the
# user's ~/.cache/wgp (`wgp.collision.geometry_cache_dir`): the tests check what this checkout's code computes. Set
# here, before the xdist workers start, so that they and the tests' subprocesses share it.
if "WGP_CACHE_DIR" not in os.environ:
    import atexit
    import shutil
    import tempfile

    os.environ["WGP_CACHE_DIR"] = tempfile.mkdtemp(prefix="wgp-test-geometry-")
    atexit.register(shutil.rmtree, os.environ["WGP_CACHE_DIR"], True)

import numpy as np
import pytest
import warp as wp

from wgp import init_warp

init_warp()  # as every wgp process does: no banner, no no-CUDA-driver line (the xdist controller does not catch them)

DEVICES = [d.alias for d in wp.get_devices()]

# The suite runs on pytest-xdist workers (pyproject: `-n auto --dist loadgroup`), one test file per worker at a
# time, so that each module fixture is built once. Files that share something machine-wide run on one worker,
# one after the other: a Ray cluster (one per machine), and the meshcat servers that tests/test_viewer.py
# counts (every live one on the machine).
_SHARED_GROUPS = {
    "test_ray.py": "ray", "test_faults.py": "ray",
    "test_viewer.py": "meshcat", "test_browser.py": "meshcat", "test_examples.py": "meshcat", "test_readme.py": "meshcat",
}


def pytest_collection_modifyitems(items):
    for item in items:
        item.add_marker(pytest.mark.xdist_group(_SHARED_GROUPS.get(item.path.name, item.path.name)))


@pytest.fixture(params=DEVICES)
def device(request):
    """Each available Warp device in turn: always "cpu", plus "cuda:N" where present."""
    return request.param


def _host_copy(self):
    raise AssertionError("a launcher copied a device array to the host (wp.array.numpy)")


@pytest.fixture
def no_host_copy(monkeypatch):
    """A context manager: inside `with no_host_copy():` any `wp.array.numpy()` (a host copy, a sync on CUDA) raises."""

    @contextlib.contextmanager
    def forbid():
        with monkeypatch.context() as m:
            m.setattr(wp.array, "numpy", _host_copy)
            yield

    return forbid


@pytest.fixture(scope="session")
def robot():
    from wgp.robot import load_robot

    return load_robot()


@pytest.fixture(scope="session")
def chain(robot):
    return robot.chain()


@pytest.fixture(scope="session")
def pk_chain(robot):
    """pytorch-kinematics serial chain of the tool link, float64: the FK / Jacobian reference."""
    import pytorch_kinematics as pk
    import torch

    return pk.build_serial_chain_from_urdf(robot.urdf_path.read_bytes(), robot.tool_link).to(dtype=torch.float64)


def random_q(chain, n, seed=0):
    """(n, dof) float32 joint positions uniform within the limits (import with `from conftest import random_q`)."""
    return np.random.default_rng(seed).uniform(chain.q_lower, chain.q_upper, (n, chain.dof)).astype(np.float32)
