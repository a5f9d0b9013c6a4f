"""`hexo-operator`: the operator's console for the CAN bridge's latched safe stop.

    hexo-operator reset [--service /can_bridge/operator_reset] [--reason TEXT] [--confirm]
                        [--key-file PATH] [--timeout S]
    hexo-operator status [--topic /hexo/status] [--timeout S]

``reset`` clears the bridge's latched safe stop through the signed service hexo_msgs/srv/
OperatorReset (link LINK_OPERATOR, key from --key-file, else $HEXO_KEY_FILE, else
~/.config/hexo/command.key). On a terminal it first asks for "yes" unless --confirm is given; without
a terminal --confirm is required. It prints the bridge's answer; exit status 0 only when the bridge
answered success, 1 when it refused, did not answer or the operator did not confirm, 2 on a usage
or key error.

``status`` prints the bridge's latest /hexo/status (transient-local, so the last one published) once:
safe_stop_active, safe_stop_reason and the exoskeleton mode. Exit 0 when one arrived, 1 otherwise.
"""
from __future__ import annotations

import argparse
import getpass
import socket
import sys
import time

from hexo_common.signing import LINK_OPERATOR, Signer, SigningKeyError, load_key
from hexo_common.topics import STATUS

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2
DEFAULT_SERVICE = "/can_bridge/operator_reset"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="hexo-operator", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("reset", help="clear the bridge's latched safe stop (signed operator reset)")
    r.add_argument("--service", default=DEFAULT_SERVICE, help=f"OperatorReset service (default {DEFAULT_SERVICE})")
    r.add_argument("--reason", default="", help="free text for the bridge's log and the bag (default: user@host)")
    r.add_argument("--confirm", action="store_true", help="do not ask for confirmation (required without a terminal)")
    r.add_argument("--key-file", default="", help="command key (default $HEXO_KEY_FILE or ~/.config/hexo/command.key)")
    r.add_argument("--timeout", type=float, default=5.0, help="seconds to wait for the service and for its answer")
    s = sub.add_parser("status", help="print the bridge's latest safe-stop state once")
    s.add_argument("--topic", default=STATUS)
    s.add_argument("--timeout", type=float, default=5.0, help="seconds to wait for a status message")
    return p


def confirm(stdin=None, stdout=None) -> bool:
    """Ask the operator to type "yes" (True only on exactly that answer, after stripping)."""
    stdin = sys.stdin if stdin is None else stdin
    stdout = sys.stdout if stdout is None else stdout
    stdout.write("This clears the exoskeleton's safe stop: the drives will follow references again, starting "
                 "from the measured joint positions.\nIs the wearer ready and the area clear? Type 'yes' to reset: ")
    stdout.flush()
    try:
        answer = stdin.readline()
    except (EOFError, KeyboardInterrupt):
        return False
    return answer.strip() == "yes"


def _default_reason() -> str:
    try:
        user = getpass.getuser()
    except Exception:
        user = "unknown"
    return f"hexo-operator reset by {user}@{socket.gethostname()}"


def _with_node(name, body):
    """Run ``body(node)`` with a node in a private rclpy context (safe to call from a process that has one)."""
    import rclpy

    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node(name, context=ctx, start_parameter_services=False)
    try:
        return body(node)
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def _spin_until(node, future, timeout):
    from rclpy.executors import SingleThreadedExecutor

    ex = SingleThreadedExecutor(context=node.context)
    ex.add_node(node)
    try:
        ex.spin_until_future_complete(future, timeout_sec=timeout)
    finally:
        ex.remove_node(node)
        ex.shutdown()


def cmd_reset(args, stdin=None, stdout=None) -> int:
    out = sys.stdout if stdout is None else stdout
    err = sys.stderr
    try:
        key = load_key(args.key_file or None)
    except SigningKeyError as e:
        print(f"hexo-operator: error: {e}", file=err, flush=True)
        return EXIT_USAGE
    if not args.confirm:
        stdin_ = sys.stdin if stdin is None else stdin
        if not (hasattr(stdin_, "isatty") and stdin_.isatty()):
            print("hexo-operator: error: not on a terminal: pass --confirm to reset without being asked", file=err,
                  flush=True)
            return EXIT_USAGE
        if not confirm(stdin_, out):
            print("not confirmed: nothing sent, the safe stop stays.", file=out, flush=True)
            return EXIT_FAILED
    signer = Signer(key, LINK_OPERATOR)
    reason = args.reason or _default_reason()

    def body(node):
        from hexo_msgs.srv import OperatorReset

        from hexo_common.ros_signing import sign_message

        client = node.create_client(OperatorReset, args.service)
        if not client.wait_for_service(timeout_sec=args.timeout):
            print(f"hexo-operator: service {args.service} not available after {args.timeout:g} s "
                  f"(is the CAN bridge running?): the safe stop stays", file=err, flush=True)
            return EXIT_FAILED
        # Signed right before sending: the bridge rejects a stale signature.
        req = sign_message(signer, OperatorReset.Request(reason=reason))
        future = client.call_async(req)
        _spin_until(node, future, args.timeout)
        if not future.done() or future.result() is None:
            print(f"hexo-operator: no answer from {args.service} within {args.timeout:g} s", file=err, flush=True)
            return EXIT_FAILED
        res = future.result()
        verdict = "safe stop cleared" if res.success else "REFUSED"
        print(f"{args.service}: {verdict}: {res.message}", file=out, flush=True)
        return EXIT_OK if res.success else EXIT_FAILED

    return _with_node("hexo_operator", body)


def format_status(msg) -> str:
    mode = msg.mode_name or str(msg.mode)
    return (f"safe_stop_active={bool(msg.safe_stop_active)} safe_stop_reason={msg.safe_stop_reason or '-'} "
            f"mode={mode}")


def cmd_status(args, stdout=None) -> int:
    out = sys.stdout if stdout is None else stdout

    def body(node):
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

        from hexo_msgs.msg import ExoStatus

        got = []
        qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        node.create_subscription(ExoStatus, args.topic, got.append, qos)
        from rclpy.executors import SingleThreadedExecutor

        ex = SingleThreadedExecutor(context=node.context)
        ex.add_node(node)
        end = time.monotonic() + args.timeout
        try:
            while not got and time.monotonic() < end:
                ex.spin_once(timeout_sec=0.05)
        finally:
            ex.remove_node(node)
            ex.shutdown()
        if not got:
            print(f"hexo-operator: no status on {args.topic} within {args.timeout:g} s (is the CAN bridge running?)",
                  file=sys.stderr, flush=True)
            return EXIT_FAILED
        print(format_status(got[-1]), file=out, flush=True)
        return EXIT_OK

    return _with_node("hexo_operator_status", body)


def main(argv=None) -> int:
    from rclpy.utilities import remove_ros_args

    full = sys.argv[1:] if argv is None else list(argv)
    args = build_parser().parse_args(remove_ros_args(["prog", *full])[1:])
    if args.timeout <= 0:
        print("hexo-operator: error: --timeout must be > 0", file=sys.stderr)
        return EXIT_USAGE
    if args.command == "reset":
        return cmd_reset(args)
    return cmd_status(args)


if __name__ == "__main__":
    sys.exit(main())
