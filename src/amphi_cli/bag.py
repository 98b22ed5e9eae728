"""``amphi bag info BAG`` (like ``ros2 bag info``) and ``amphi bag repair BAG`` (after a crashed recorder)."""

from __future__ import annotations

import argparse
from pathlib import Path

from amphi_cli.common import CliError


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser("bag", help="inspect or repair a recorded bag")
    sub = p.add_subparsers(dest="bag_command", required=True, parser_class=type(p))
    info = sub.add_parser("info", help="files, size, storage, duration, start/end, per-topic type and count")
    info.add_argument("bag", help="bag directory")
    info.set_defaults(func=run_info)
    fix = sub.add_parser("repair", help="make a bag whose recorder was killed readable; rebuild metadata.yaml")
    fix.add_argument("bag", help="bag directory (no recorder may be writing it)")
    fix.set_defaults(func=run_repair)
    sub.metavar = "{" + ",".join(sub.choices) + "}"  # argparse's usage spelling, not the dest, in "required: …"


def bag_dir(path: str) -> Path:
    """``path`` if it is a bag directory: metadata.yaml, storage files, or an unfinished split (``.writing/``);
    CliError otherwise (so that neither ``info`` nor ``repair`` mistakes any folder for a broken bag)."""
    from amphi_ros.bag.metadata import METADATA_NAME  # imported here: `amphi bag --help` loads no yaml or rosbags
    from amphi_ros.bag.split import STAGING_NAME

    bag = Path(path)
    if not bag.is_dir():
        raise CliError(f"{bag}: not a bag directory ({'not a directory' if bag.exists() else 'no such directory'})")
    if not ((bag / METADATA_NAME).is_file() or any(bag.glob("*.mcap")) or (bag / STAGING_NAME).is_dir()):
        raise CliError(f"{bag}: not a bag (no {METADATA_NAME}, no .mcap files, no unfinished {STAGING_NAME}/)"
                       + run_dir_hint(bag))
    return bag


def run_dir_hint(folder: Path) -> str:
    """Where the bag is, if ``folder`` is a run directory (``amphi run --run-dir``: summary.json) and not a bag."""
    if not (folder / "summary.json").is_file():
        return ""
    recorded = _recorded_bag(folder)
    where = f"its bag is {recorded}" if recorded else "its bag, if it was recorded, is the directory given to --record"
    return f"; it is an amphi run directory (summary.json): amphi run printed its summary table, and {where}"


def _recorded_bag(run_dir: Path) -> str:
    """The bag_dir of the run's params/recorder.yaml (``amphi run --record``), "" if there is none."""
    import yaml

    try:
        params = yaml.safe_load((run_dir / "params" / "recorder.yaml").read_text(encoding="utf-8"))
        return next(str(v["ros__parameters"]["bag_dir"]) for v in params.values())
    except (OSError, UnicodeDecodeError, yaml.YAMLError, AttributeError, KeyError, TypeError, StopIteration):
        return ""  # not recorded, or a file not of amphi run: the generic hint


def run_info(args: argparse.Namespace) -> int:
    from amphi_ros.bag import MetadataError, bag_info, format_bag_info  # imported here: as in bag_dir

    bag = bag_dir(args.bag)
    try:
        info = bag_info(bag)
    except MetadataError as exc:
        raise CliError(f"{exc} (amphi bag repair {bag})") from None
    print(format_bag_info(info), end="")
    return 0


def run_repair(args: argparse.Namespace) -> int:
    from amphi_ros.bag import MetadataError, repair  # imported here: as in bag_dir

    bag = bag_dir(args.bag)
    try:
        report = repair(bag)
    except (OSError, MetadataError) as exc:
        raise CliError(f"{bag}: repair failed: {exc}") from None
    print(report.format())
    return 0
