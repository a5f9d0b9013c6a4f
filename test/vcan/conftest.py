"""Fixtures of the `vcan` group: tests over a REAL SocketCAN vcan0 (see tools/vcan_vm.sh).

Every test under test/vcan/ is marked `vcan` automatically, so the host group (`-m "not vcan"`)
never runs them and the VM group (`-m vcan`) runs all of them. Without SocketCAN they skip with
the reason; tools/vcan_vm.sh fails the group when it ran nothing or skipped everything, so in
`make test` (where the VM provides vcan0) a skip can never pass silently.
"""
from __future__ import annotations

import os
import pathlib
import signal
import subprocess
import sys

import pytest

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import vcanutil  # noqa: E402  (the helpers live next to the tests)

HERE = pathlib.Path(__file__).resolve().parent


def pytest_configure(config):
    """In the VM: measure the Python slowdown once (HEXO_HOST_CALIBRATION comes from the host)
    and export it as HEXO_VCAN_SLOWDOWN for vcanutil.timeout_scale() and child processes.

    The group's nodes spin the SingleThreadedExecutor ($HEXO_EXECUTOR=single, unless set): with
    the EventsExecutor (the default elsewhere) the bridge-and-simulator test twice lost the
    simulated drives to command timeouts under the VM's x14 slowdown (docs/decisions.md,
    "Executors"); the host tests and the demo run the EventsExecutor."""
    os.environ.setdefault("HEXO_EXECUTOR", "single")
    host = os.environ.get("HEXO_HOST_CALIBRATION")
    if not host or "HEXO_VCAN_SLOWDOWN" in os.environ:
        return
    here = vcanutil.calibration_seconds()
    os.environ["HEXO_VCAN_SLOWDOWN"] = f"{max(1.0, here / float(host)):.1f}"
    if os.environ.get("HEXO_VCAN_TIMINGS"):
        with open(os.environ["HEXO_VCAN_TIMINGS"], "a") as fh:
            fh.write(f"calibration={here:.4f}\n")


def pytest_report_header(config):
    if os.environ.get("HEXO_VCAN_SLOWDOWN"):
        return f"vcan: python slowdown x{os.environ['HEXO_VCAN_SLOWDOWN']} (waits scale by it)"
    return None


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config, items):
    for item in items:
        if HERE in pathlib.Path(str(item.fspath)).resolve().parents:
            item.add_marker(pytest.mark.vcan)


@pytest.fixture(scope="session")
def vcan_channel() -> str:
    """Name of a usable, UP SocketCAN interface (vcan0), created when we are root; else skip."""
    try:
        return vcanutil.ensure_vcan(vcanutil.CHANNEL)
    except vcanutil.VcanUnavailable as exc:
        pytest.skip(f"no SocketCAN: {exc}")


@pytest.fixture
def vcan(vcan_channel) -> str:
    """Per test: vcan0 again up at the start (a previous test may have taken it down/deleted it)."""
    if not vcanutil.link_exists(vcan_channel) and vcanutil.is_root():
        vcanutil.create_vcan(vcan_channel)
    if not vcanutil.link_is_up(vcan_channel):
        vcanutil.set_link(True, vcan_channel)
    yield vcan_channel
    if vcanutil.is_root():  # leave it as found for the next test
        if not vcanutil.link_exists(vcan_channel):
            vcanutil.create_vcan(vcan_channel)
        elif not vcanutil.link_is_up(vcan_channel):
            vcanutil.set_link(True, vcan_channel)


@pytest.fixture
def needs_root():
    """Tests that add/delete/bounce links need CAP_NET_ADMIN (root in the VM)."""
    if not vcanutil.is_root():
        pytest.skip("needs root (ip link set/add/del)")


@pytest.fixture
def can_bus(vcan):
    """Factory of python-can socketcan buses on vcan0, all shut down after the test."""
    import can

    buses = []

    def make(**kwargs):
        bus = can.Bus(interface="socketcan", channel=vcan, **kwargs)
        buses.append(bus)
        return bus

    yield make
    for bus in buses:
        try:
            bus.shutdown()
        except Exception:  # the interface may have been deleted under it
            pass


@pytest.fixture
def raw_socket(vcan):
    """Factory of raw CAN sockets (vcanutil.open_raw) on vcan0, closed after the test."""
    socks = []

    def make(**kwargs):
        sock = vcanutil.open_raw(vcan, **kwargs)
        socks.append(sock)
        return sock

    yield make
    for sock in socks:
        sock.close()


@pytest.fixture
def spawn(request):
    """Start a process (a node's console script) with its output in the artifacts dir; all are
    stopped (SIGINT, then SIGKILL) after the test. `spawn(argv, name=None, env=None) -> Popen`."""
    procs = []

    def start(argv, name=None, env=None):
        name = name or pathlib.Path(argv[0]).name
        log_path = vcanutil.artifacts_dir() / f"{request.node.name}.{name}.log"
        log = open(log_path, "wb")
        proc = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT,
                                env={**os.environ, **(env or {})}, start_new_session=True)
        proc.log_path = log_path
        procs.append((proc, log))
        return proc

    yield start
    grace = 5.0 * vcanutil.timeout_scale()
    for proc, log in procs:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGINT)
            try:
                proc.wait(grace)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
        log.close()
