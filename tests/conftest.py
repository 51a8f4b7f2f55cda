"""Shared test fixtures: every kernel test runs on every available Warp device; the Panda chain and its
pytorch-kinematics reference (for the FK, Jacobian and IK tests)."""

import contextlib

import numpy as np
import pytest
import warp as wp

wp.config.quiet = True
wp.init()

DEVICES = [d.alias for d in wp.get_devices()]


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
