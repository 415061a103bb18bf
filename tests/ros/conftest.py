"""ROS domain fixtures: every test talks on a ROS_DOMAIN_ID of its own, over loopback only.

Each test module owns a block of ten domain ids (`ros_helpers.DOMAIN_BLOCKS`), handed out in
turn, so modules running in parallel (pytest-xdist workers) never see each other's traffic."""

from __future__ import annotations

import pytest
from ros_helpers import DomainIds


@pytest.fixture(scope="module")
def ros_domains(request) -> DomainIds:
    """The ids of this module's block; module-scoped fixtures that start nodes take theirs
    with ``ros_domains.next()``."""
    return DomainIds(request.path.stem)


@pytest.fixture
def ros_domain(ros_domains: DomainIds, monkeypatch) -> int:
    """A domain id of this test's own, also set in this process's environment (with LOCALHOST
    discovery) for anything that reads it from there."""
    domain = ros_domains.next()
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.setenv("ROS_STATIC_PEERS", "")
    monkeypatch.delenv("ROS_LOCALHOST_ONLY", raising=False)
    return domain
