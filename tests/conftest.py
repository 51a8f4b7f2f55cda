"""Shared test fixtures: every kernel test runs on every available Warp device."""

import pytest
import warp as wp

wp.config.quiet = True
wp.init()

DEVICES = [d.alias for d in wp.get_devices()]


@pytest.fixture(params=DEVICES)
def device(request):
    """Each available Warp device in turn: always "cpu", plus "cuda:N" where present."""
    return request.param


@pytest.fixture(scope="session")
def robot():
    from wgp.robot import load_robot

    return load_robot()
