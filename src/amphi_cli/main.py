"""The ``amphi`` console command: one entry point, a subcommand per job."""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from amphi_cli.common import EXIT_USAGE, CliError
from amphi_formation.scenario import ScenarioError

# Each module registers its subcommands with ``register(subparsers)`` and sets ``func`` on them.
SUBCOMMAND_MODULES = ("amphi_cli.check", "amphi_cli.simulate", "amphi_cli.run", "amphi_cli.nodes",
                      "amphi_cli.record", "amphi_cli.report", "amphi_cli.bag")


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        print(f"amphi: error: {message} (see amphi {self.prog.split()[-1]} --help)", file=sys.stderr)
        raise SystemExit(EXIT_USAGE)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="amphi", description="Edge-event formation control for amphibious spherical robots")
    subparsers = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name in SUBCOMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:  # subcommand not part of this build
                continue
            raise
        module.register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args_list = list(sys.argv[1:] if argv is None else argv)
    # ROS arguments belong to the node, not to argparse.
    ros_args: list[str] = []
    if "--ros-args" in args_list:
        cut = args_list.index("--ros-args")
        args_list, ros_args = args_list[:cut], args_list[cut:]
    parser = build_parser()
    args = parser.parse_args(args_list)
    args.ros_args = ros_args
    try:
        return int(args.func(args) or 0)
    except (CliError, ScenarioError) as exc:
        print(f"amphi: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("amphi: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
