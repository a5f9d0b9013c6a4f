"""`hexo-operator` against a tiny in-test OperatorReset service that verifies the signature.

The service accepts a request only when MessageVerifier(Verifier(deployment key)) accepts it.
Shown: the CLI's signed reset is accepted (exit 0, answer printed); a CLI with another key, an
unsigned request, a request changed after signing and a replayed request are all rejected by the
verifier; without a terminal --confirm is required; on a terminal only "yes" sends; a missing key
or an absent service are clear errors; `status` prints the latched /hexo/status once.
"""
from __future__ import annotations

import io
import subprocess
import sys
import threading

import pytest

pytest.importorskip("rclpy")
pytest.importorskip("hexo_msgs.msg")

from hexo_common import operator_cli  # noqa: E402
from hexo_common.ros_signing import MessageVerifier, sign_message  # noqa: E402
from hexo_common.signing import LINK_OPERATOR, Signer, Verifier, create_key_file, load_key  # noqa: E402

SERVICE = "/test_bridge/operator_reset"


class FakeBridge:
    """OperatorReset service (and a latched /hexo/status) in a private context, spun in a thread."""

    def __init__(self, key, service=SERVICE):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

        from hexo_msgs.msg import ExoStatus
        from hexo_msgs.srv import OperatorReset

        self.ctx = rclpy.context.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node("fake_bridge", context=self.ctx, start_parameter_services=False)
        self.verifier = MessageVerifier(Verifier(key))
        self.requests = []
        self.client = None
        self.node.create_service(OperatorReset, service, self._on_reset)
        self.status_pub = self.node.create_publisher(
            ExoStatus, "/test_bridge/status",
            QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self._running = True
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _on_reset(self, req, res):
        reason = self.verifier.check(req)
        self.requests.append((req.reason, reason))
        res.success = reason is None
        res.message = "safe stop cleared" if reason is None else f"rejected: {reason}"
        return res

    def _spin(self):
        while self._running:
            self.executor.spin_once(timeout_sec=0.05)

    def call(self, req, timeout=10.0):
        """Send ``req`` (or ``req()``, built once the service is matched) from a client of the test (not the CLI)."""
        import time

        if self.client is None:
            from hexo_msgs.srv import OperatorReset

            self.client = self.node.create_client(OperatorReset, SERVICE)
            assert self.client.wait_for_service(timeout_sec=timeout)
        future = self.client.call_async(req() if callable(req) else req)
        deadline = time.monotonic() + timeout
        while not future.done() and time.monotonic() < deadline:
            time.sleep(0.01)
        assert future.done(), "no answer from the fake bridge"
        return future.result()

    def close(self):
        import rclpy

        self._running = False
        self._thread.join(2)
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)


@pytest.fixture()
def key_file(tmp_path, monkeypatch):
    path = tmp_path / "command.key"
    create_key_file(str(path))
    monkeypatch.setenv("HEXO_KEY_FILE", str(path))
    return path


@pytest.fixture()
def bridge(key_file):
    b = FakeBridge(load_key(str(key_file)))
    yield b
    b.close()


def _args(*extra):
    return operator_cli.build_parser().parse_args(["reset", "--service", SERVICE, "--timeout", "10", *extra])


def test_signed_reset_is_accepted_and_printed(bridge, capsys):
    assert operator_cli.main(["reset", "--service", SERVICE, "--reason", "wearer seated", "--confirm",
                              "--timeout", "10"]) == 0
    out = capsys.readouterr().out
    assert f"{SERVICE}: safe stop cleared: safe stop cleared" in out
    assert bridge.requests == [("wearer seated", None)]
    assert bridge.verifier.accepted == 1


def test_wrong_key_unsigned_changed_and_replayed_requests_are_rejected(bridge, tmp_path, capsys):
    from hexo_msgs.srv import OperatorReset

    other = tmp_path / "other.key"
    create_key_file(str(other))
    assert operator_cli.main(["reset", "--service", SERVICE, "--confirm", "--key-file", str(other),
                              "--reason", "intruder", "--timeout", "10"]) == 1
    assert f"{SERVICE}: REFUSED: rejected: forged" in capsys.readouterr().out
    assert bridge.call(OperatorReset.Request(reason="unsigned")).message == "rejected: unsigned"
    signer = Signer(load_key(), LINK_OPERATOR)
    req = sign_message(signer, OperatorReset.Request(reason="genuine"))
    changed = OperatorReset.Request(reason="genuine!", signature=req.signature)
    assert bridge.call(changed).message == "rejected: forged"
    assert bridge.call(req).success
    assert bridge.call(req).message == "rejected: replayed"
    assert [r for _, r in bridge.requests] == ["forged", "unsigned", "forged", None, "replayed"]
    assert dict(bridge.verifier.rejected) == {"forged": 2, "unsigned": 1, "replayed": 1}


class FakeTTY(io.StringIO):
    def isatty(self):
        return True


def test_confirmation(bridge, capsys):
    # No terminal and no --confirm: refused before anything is sent.
    assert operator_cli.cmd_reset(_args(), stdin=io.StringIO("yes\n")) == 2
    assert "pass --confirm" in capsys.readouterr().err
    out = io.StringIO()
    assert operator_cli.cmd_reset(_args(), stdin=FakeTTY("y\n"), stdout=out) == 1
    assert "Type 'yes'" in out.getvalue() and "nothing sent" in out.getvalue()
    assert bridge.requests == []
    out = io.StringIO()
    assert operator_cli.cmd_reset(_args("--reason", "asked"), stdin=FakeTTY(" yes \n"), stdout=out) == 0
    assert bridge.requests == [("asked", None)]
    assert operator_cli.confirm(FakeTTY(""), io.StringIO()) is False


def test_missing_key_and_absent_service(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("HEXO_KEY_FILE", str(tmp_path / "none.key"))
    assert operator_cli.main(["reset", "--confirm", "--service", SERVICE]) == 2
    err = capsys.readouterr().err
    assert "no command key at" in err and "hexo-keygen" in err
    path = tmp_path / "k"
    create_key_file(str(path))
    assert operator_cli.main(["reset", "--confirm", "--key-file", str(path), "--service", "/nobody/operator_reset",
                              "--timeout", "0.5"]) == 1
    assert "not available" in capsys.readouterr().err


def test_status_prints_the_latched_status_once(bridge, capsys):
    from hexo_msgs.msg import ExoStatus

    assert operator_cli.main(["status", "--topic", "/test_bridge/status", "--timeout", "0.5"]) == 1
    m = ExoStatus(mode=ExoStatus.MODE_SAFE_STOP, mode_name="SAFE_STOP", safe_stop_active=True,
                  safe_stop_reason="SENSOR_STALE")
    bridge.status_pub.publish(m)
    assert operator_cli.main(["status", "--topic", "/test_bridge/status", "--timeout", "10"]) == 0
    assert "safe_stop_active=True safe_stop_reason=SENSOR_STALE mode=SAFE_STOP" in capsys.readouterr().out


def test_console_entry_point_runs_as_a_process(bridge):
    proc = subprocess.run([sys.executable, "-m", "hexo_common.operator_cli", "reset", "--confirm", "--service",
                           SERVICE, "--reason", "from a process", "--timeout", "15"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert "safe stop cleared" in proc.stdout
    assert bridge.requests == [("from a process", None)]
