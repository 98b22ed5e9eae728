"""The ``amphi`` console command: one entry point, a subcommand per job.

Each command lives in its own module with a ``register(subparsers)`` that adds its parser and sets ``func``. Only the
module of the command being run is imported (``amphi check`` needs neither rclpy nor matplotlib); the other commands
appear in ``amphi --help`` from ``COMMANDS`` alone. A command module imports only light modules at its top (argparse,
the stdlib, stdlib-only constants such as ``amphi_formation.heartbeat``) and its implementation inside ``func``, so
``amphi <command> --help`` loads no numpy, yaml or rclpy (test/amphi_cli/test_lazy_imports.py). Adding a command:
its module, and one line in ``COMMANDS``.

``main`` is the one guarded entry: whatever a command raises ends as one line on stderr and an exit status of
``EXIT_STATUSES`` (README "Bad input and limits"), never a traceback — bad input (a ``CliError``/``ScenarioError``,
an unreadable or unwritable path) is 2, an exhausted resource is 2 with what to bound, anything else is a bug in
amphi: exit 70 with the exception in one line (``AMPHI_DEBUG=1`` prints the traceback).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import sys
import traceback
from collections.abc import Sequence

EXIT_OK = 0
EXIT_FAILED = 1  # the run could not complete: a node died, readiness timed out
EXIT_USAGE = 2  # bad input (one line on stderr); amphi_cli.common re-exports it
EXIT_CONTACT = 3  # simulate/run: two robots came closer than 2r (--allow-contact: 0)
EXIT_NO_FORMATION = 4  # simulate/run: the formation did not form (--allow-no-formation: 0)
EXIT_WARNINGS = 5  # check --strict: the scenario is valid but check warned; run: an intruder (orchestrator.session)
EXIT_INTERNAL = 70  # a bug in amphi (EX_SOFTWARE): one line naming the exception
EXIT_SIGNAL_BASE = 128  # 130 on SIGINT, 143 on SIGTERM

EXIT_STATUSES: dict[int, str] = {
    EXIT_OK: "done",
    EXIT_FAILED: "run: a node died or never became ready; start/stop: not confirmed within --timeout",
    EXIT_USAGE: "bad input: one line naming the field or option and the reason; nothing was started",
    EXIT_CONTACT: "simulate/run: two robots came within 2r of each other (--allow-contact keeps 0)",
    EXIT_NO_FORMATION: "simulate/run: the largest final |de| is above --formation-tolerance "
                       "(--allow-no-formation keeps 0)",
    EXIT_WARNINGS: "check --strict: valid, with warnings; run: done, but a node not of the run published on a "
                   "guarded topic",
    EXIT_INTERNAL: "a bug in amphi (AMPHI_DEBUG=1 shows the traceback)",
    EXIT_SIGNAL_BASE + 2: "interrupted (SIGINT)",
    EXIT_SIGNAL_BASE + 15: "terminated (SIGTERM)",
}
MAX_MESSAGE_CHARS = 1_000

COMMANDS: dict[str, tuple[str, str]] = {
    "check": ("amphi_cli.check", "validate a scenario and print its graph, eigenvalues and γ bound"),
    "simulate": ("amphi_cli.simulate", "run a scenario in the batch engine (no ROS)"),
    "run": ("amphi_cli.run", "run a scenario as a distributed ROS 2 system (sim + robot processes)"),
    "robot": ("amphi_cli.nodes", "run one robot node (on a robot, or by hand)"),
    "sim": ("amphi_cli.nodes", "run the simulator node (by hand; `amphi run` starts everything at once)"),
    "thrusters": ("amphi_cli.thrusters", "run robot I's thruster layer: cmd_vel -> jets -> motor controller"),
    "start": ("amphi_cli.startstop", "start (or resume) a fleet without the sim: the latched /formation/start"),
    "stop": ("amphi_cli.startstop", "e-stop: every thruster zero, every robot node holds until `amphi start`"),
    "perception": ("amphi_cli.perception", "run robot I's camera pipeline: a perception node, or offline over images"),
    "record": ("amphi_cli.record", "record topics into a rosbag2 bag (MCAP) until Ctrl-C"),
    "report": ("amphi_cli.report", "metrics table and PNG plots of a recorded run (a bag)"),
    "bag": ("amphi_cli.bag", "inspect or repair a recorded bag"),
    "play": ("amphi_cli.play", "replay a recorded bag into the live view (Foxglove WebSocket)"),
}
"""command -> (the module that registers it, its one-line help)."""


TRAILING_POSITIONALS = "trailing_positionals"
"""``set_defaults(trailing_positionals=DEST)``: the command's list positional DEST also takes the positionals given
after its options."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        say_error(f"{message} (see {self.prog} --help)")  # prog is the whole path: "amphi bag info"
        raise SystemExit(EXIT_USAGE)

    def parse_args(self, args: Sequence[str] | None = None,  # type: ignore[override]
                   namespace: argparse.Namespace | None = None) -> argparse.Namespace:
        # argparse reports unknown arguments from the top parser; the subcommand that got them has the help
        parsed, extras = self.parse_known_args(args, namespace)
        if extras:
            chosen = _chosen(self, parsed)
            # argparse fills a list positional before the options that follow it ("record BAG --scenario S /clock"
            # leaves /clock over): a command that names such a list takes what is left of its positionals
            dest = chosen.get_default(TRAILING_POSITIONALS)
            if dest and not any(e.startswith("-") for e in extras):
                setattr(parsed, dest, [*getattr(parsed, dest), *extras])
                return parsed
            chosen.error(f"unrecognized arguments: {' '.join(extras)}")
        return parsed


def _chosen(parser: argparse.ArgumentParser, args: argparse.Namespace) -> argparse.ArgumentParser:
    """The innermost (sub)command parser ``args`` went through (``amphi bag info``'s for ``amphi bag info X``)."""
    for action in parser._actions:  # argparse offers no public view of a parser's subparsers
        if isinstance(action, argparse._SubParsersAction):
            sub = action.choices.get(getattr(args, action.dest or "", None) or "")
            if sub is not None:
                return _chosen(sub, args)
    return parser


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser with ``command`` fully registered (every command if None) and the others as one-line entries."""
    parser = _Parser(prog="amphi", description="Edge-event formation control for amphibious spherical robots",
                     epilog="exit status: " + "; ".join(f"{k} {v}" for k, v in EXIT_STATUSES.items()))
    subparsers = parser.add_subparsers(dest="command", required=True, parser_class=_Parser, metavar="COMMAND")
    wanted = {COMMANDS[command][0]} if command in COMMANDS else {m for m, _ in COMMANDS.values()}
    if command is not None and command not in COMMANDS:
        wanted = set()  # an unknown or missing command: argparse says so, listing the commands
    for module in dict.fromkeys(m for m, _ in COMMANDS.values()):
        if module in wanted:
            importlib.import_module(module).register(subparsers)
    for name, (_, help_text) in COMMANDS.items():
        if name not in subparsers.choices:
            subparsers.add_parser(name, help=help_text, add_help=False)
    return parser


def _command(args: Sequence[str]) -> str | None:
    """The subcommand named on the command line (the first argument that is not an option)."""
    return next((a for a in args if not a.startswith("-")), None)


def say_error(message: object, prefix: str = "amphi: error: ") -> None:
    """One line on stderr: control characters escaped (a message may quote user input), at most
    MAX_MESSAGE_CHARS."""
    text = "".join(c if c.isprintable() else repr(c)[1:-1] for c in str(message))
    if len(text) > MAX_MESSAGE_CHARS:
        text = text[:MAX_MESSAGE_CHARS - 1] + "…"
    with contextlib.suppress(OSError, ValueError):  # stderr closed or a broken pipe: nothing left to tell
        print(f"{prefix}{text}", file=sys.stderr, flush=True)


def main(argv: Sequence[str] | None = None) -> int:
    """Run one command; every outcome is an exit status of EXIT_STATUSES (see the module docstring)."""
    try:
        return _guarded(argv)
    except SystemExit as exc:  # argparse (--help: 0; usage: 2) and common.fail
        return exc.code if isinstance(exc.code, int) else (EXIT_OK if exc.code is None else EXIT_USAGE)


def _guarded(argv: Sequence[str] | None) -> int:
    try:
        return _main(argv)
    except KeyboardInterrupt:
        say_error("interrupted", prefix="amphi: ")
        return EXIT_SIGNAL_BASE + 2
    except Exception as exc:  # every failure: one line and its status
        return _report(exc)


def _is_user_error(exc: BaseException) -> bool:
    """A ``CliError`` or ``ScenarioError``, looked up among the loaded modules: if one was raised its module is
    loaded, and ``amphi --help`` need not import the scenario code to catch it."""
    kinds = [getattr(sys.modules.get(module), name, None) for module, name in
             (("amphi_cli.common", "CliError"), ("amphi_formation.fields", "ScenarioError"))]
    return any(isinstance(kind, type) and isinstance(exc, kind) for kind in kinds)


def _report(exc: Exception) -> int:
    """Say what went wrong in one line; the exit status for it."""
    if _is_user_error(exc):
        say_error(exc)
        return EXIT_USAGE
    if isinstance(exc, MemoryError):
        say_error("out of memory: the input is too large for this machine (see README \"Bad input and limits\")")
        return EXIT_USAGE
    if isinstance(exc, RecursionError):
        say_error("the input is nested too deeply (see README \"Bad input and limits\")")
        return EXIT_USAGE
    if isinstance(exc, OSError):  # a path the checks did not foresee: name it
        where = f"{exc.filename}: " if exc.filename else ""
        say_error(f"{where}{exc.strerror or exc}")
        return EXIT_USAGE
    if os.environ.get("AMPHI_DEBUG"):  # a bug: one line, the traceback on request
        traceback.print_exception(exc)
    say_error(f"internal error, please report it: {type(exc).__name__}: {exc} (AMPHI_DEBUG=1 shows the traceback)")
    return EXIT_INTERNAL


def _main(argv: Sequence[str] | None) -> int:
    args_list = list(sys.argv[1:] if argv is None else argv)
    # ROS arguments belong to the node, not to argparse.
    ros_args: list[str] = []
    if "--ros-args" in args_list:
        cut = args_list.index("--ros-args")
        args_list, ros_args = args_list[:cut], args_list[cut:]
    command = _command(args_list)
    parser = build_parser(command if command is not None else "")
    args = parser.parse_args(args_list)
    args.ros_args = ros_args
    return int(args.func(args) or 0)


if __name__ == "__main__":
    raise SystemExit(main())
