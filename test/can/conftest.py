"""Shared fixtures of the CAN tests: the shipped protocol, an in-process virtual bus, a recording sink."""
import itertools
import pathlib

import can
import pytest

from hexo_can_bridge.protocol import Protocol

CONFIG = pathlib.Path(__file__).resolve().parents[2] / "config"
_channels = itertools.count()


@pytest.fixture
def proto():
    return Protocol.load(CONFIG / "hexo.dbc", CONFIG / "can_mapping.yaml")


@pytest.fixture
def channel():
    return f"hexo-test-{next(_channels)}"


@pytest.fixture
def peer(channel):
    """The 'exoskeleton' side of a python-can virtual bus (frames it sends reach the bridge)."""
    bus = can.Bus(interface="virtual", channel=channel)
    yield bus
    bus.shutdown()


class FakeClock:
    def __init__(self, t=100.0):
        self.t = t

    def __call__(self):
        return self.t

    def advance(self, dt):
        self.t += dt


@pytest.fixture
def clock():
    return FakeClock()


class RecordingSink:
    def __init__(self):
        self.joint_states, self.imus, self.wrenches, self.shoe, self.statuses = [], [], [], [], []

    def joint_state(self, s): self.joint_states.append(s)
    def imu(self, s): self.imus.append(s)
    def wrench(self, s): self.wrenches.append(s)
    def shoes(self, s): self.shoe.append(s)
    def status(self, s): self.statuses.append(s)

    def count(self):
        return sum(map(len, (self.joint_states, self.imus, self.wrenches, self.shoe, self.statuses)))


@pytest.fixture
def sink():
    return RecordingSink()
