"""A lab of three hosts for the multi-host tests: network namespaces on one bridge, each with
its own sshd (``swarm.runtime.hostlab``), made once per session and removed at the end
(also when a test failed)."""

import os

import pytest

from swarm.runtime.hostlab import HostLab, namespaces


@pytest.fixture(scope="session")
def lab(tmp_path_factory):
    if os.geteuid() != 0:
        pytest.fail("the multi-host tests need root (network namespaces, sshd)")
    lab = HostLab(tmp_path_factory.mktemp("lab"), 3)
    try:
        lab.up()
        yield lab
    finally:
        left = lab.down()
        assert left == [] and not set(lab.state["namespaces"]) & set(namespaces())
