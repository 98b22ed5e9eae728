"""``amphi perception``: robot I's camera pipeline (image sensing, docs/design.md §20), live or offline.

Live (a node, on a robot or by hand; ``amphi run`` starts one per robot itself)::

    amphi perception --scenario config/images_triangle.yaml --id 1 --domain-id 42 [--calibration DIR]

runs ``amphi_ros.perception_node`` in this process: it takes ``/robot1/stereo{k}/{left,right}/image_rect`` and
``camera_info`` and publishes ``/robot1/stereo/points`` for the robot node (started with the same scenario, whose
parameter ``stereo_publishers`` then names ``/robot1/perception``: ``amphi robot`` sets it under image sensing).

Offline, over recorded footage, writing the measurements (CSV, or JSON with the reject counts)::

    amphi perception --scenario S --id 1 --images DIR [--rectify] [--calibration DIR] --out detections.csv
    amphi perception --scenario S --id 1 --bag BAG [--calibration DIR] --out detections.csv

``--images``: ``DIR/stereo{k}/left|right/NAME.png`` (``amphi_perception.offline``); ``--bag``: a rosbag2 bag
holding the robot's image (and camera_info) topics, frames grouped by their stamps. The calibration is the
directory's camera_info YAML files (``stereo{k}_left.yaml``, ``stereo{k}_right.yaml``), else the scenario's rigs.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from amphi_cli.common import CliError
from amphi_cli.nodes import _common, _prepare_dir, _resolve, _set_environment, announced
from amphi_cli.outputs import output_file

if TYPE_CHECKING:
    from amphi_formation.scenario import Scenario


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "perception", help="run robot I's camera pipeline: a perception node, or offline over images or a bag",
        description="Image sensing: detect, match and triangulate the other robots in robot I's stereo pairs. "
                    "Without --images/--bag it runs the perception node (arguments after --ros-args go to it); "
                    "with them it writes the measurements of recorded footage.")
    _common(p)
    p.add_argument("--id", type=int, required=True, dest="robot_id", metavar="I", help="robot id in the scenario")
    p.add_argument("--calibration", metavar="DIR",
                   help="camera_info YAML files of the robot's rigs (stereo<k>_left.yaml, stereo<k>_right.yaml; "
                        "default: the scenario's rigs)")
    p.add_argument("--run-dir", metavar="DIR", help="node mode: where the parameters go (default: a temporary "
                                                    "directory)")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--images", metavar="DIR", help="offline: a folder of stereo pairs")
    src.add_argument("--bag", metavar="BAG", help="offline: a rosbag2 bag of the robot's image topics")
    p.add_argument("--rectify", action="store_true", help="offline --images: the images are raw; rectify them with "
                                                          "the calibration first")
    p.add_argument("--out", metavar="FILE", help="offline: write the detections here (.csv or .json; default: "
                                                 "CSV on stdout)")
    p.set_defaults(func=run)


def _robot(sc: Scenario, rid: int) -> None:
    if not sc.sensing.spec.images:
        raise CliError(f"sensing.mode: {sc.name} uses {sc.sensing.mode!r}; perception needs sensing.mode: images")
    if rid not in sc.ids:
        raise CliError(f"--id {rid}: not a robot of {sc.name} (robots {', '.join(map(str, sc.ids))})")
    if not sc.robots[sc.index(rid)].controlled:
        raise CliError(f"--id {rid}: robot {rid} of {sc.name} is scripted: it has no cameras to perceive with")


def run(args: argparse.Namespace) -> int:
    from amphi_formation.scenario import ScenarioError  # imported here: `amphi perception --help` loads no numpy

    sc = _resolve(args)
    _robot(sc, args.robot_id)
    if args.calibration is not None and not Path(args.calibration).is_dir():
        raise CliError(f"--calibration {args.calibration}: not a directory")
    if args.images is None and args.bag is None:
        if args.rectify or args.out:
            raise CliError("--rectify and --out are for offline use (--images or --bag)")
        return _run_node(args, sc)
    if args.out is not None:  # before the work, as every command's output paths (amphi_cli.outputs)
        if Path(args.out).suffix.lower() not in (".csv", ".json"):
            raise CliError(f"--out {args.out}: expected a .csv or .json file")
        output_file(args.out, "--out")
        if args.bag is not None and Path(args.out).resolve().is_relative_to(Path(args.bag).resolve()):
            raise CliError(f"--out {args.out}: inside the bag --bag {args.bag} (it would change the bag)")
    try:
        return _run_offline(args, sc)
    except ScenarioError as exc:
        raise CliError(str(exc)) from exc


def _run_node(args: argparse.Namespace, sc: Scenario) -> int:
    import shutil

    from amphi_cli.orchestrator.plan import write_scenario
    from amphi_msgs_py import topics
    from amphi_ros.params import ANY_NODE, perception_params, write_params

    rid = args.robot_id
    temporary = not args.run_dir
    directory = _prepare_dir(Path(args.run_dir) if args.run_dir
                             else Path(tempfile.mkdtemp(prefix=f"amphi-perception{rid}-")))
    try:
        scenario_file = write_scenario(sc, directory / "scenario.yaml", args.allow_gamma_above_bound)
        params = write_params(directory / "params" / f"perception{rid}.yaml", ANY_NODE,
                              perception_params(scenario_file, rid, args.mode, directory, args.realtime_factor,
                                                args.calibration))
        _set_environment(args, directory, large_data=True, image_reader=True)
        banner = f"amphi perception: robot {rid} of {sc.name} ({args.mode}), parameters {params}"
        from amphi_ros.perception_node import PerceptionNode
        from amphi_ros.runtime import run_node

        return run_node(announced(banner, PerceptionNode),
                        ["amphi-perception", "--ros-args", "--params-file", str(params),
                         "-r", f"__ns:={topics.robot_namespace(rid)}", *getattr(args, "ros_args", [])])
    finally:
        if temporary:
            shutil.rmtree(directory, ignore_errors=True)


def _run_offline(args: argparse.Namespace, sc: Scenario) -> int:
    from amphi_formation.sensing.images import ImagingOptions
    from amphi_perception.offline import Frame, folder_frames, perceive_frames, write_rows
    from amphi_perception.perceiver import load_calibrations, make_perceiver, scenario_rigs

    rid = args.robot_id
    cals = load_calibrations(sc, rid, args.calibration)
    perceiver = make_perceiver(sc, rid, cals)
    sizes = [(rig.width, rig.height) for rig in scenario_rigs(sc, rid)]
    frames: Iterator[Frame]
    if args.images is not None:
        root = Path(args.images)
        if not root.is_dir():
            raise CliError(f"--images {root}: not a directory")
        frames = folder_frames(root, len(sizes), ImagingOptions.of(sc.sensing).camera_rate)
    else:
        if args.rectify:
            raise CliError("--rectify: only with --images (bag topics are image_rect, already rectified)")
        frames = bag_frames(Path(args.bag), sc, rid, perceiver, cals)
    rows = list(perceive_frames(perceiver, frames, sizes, cals, rectify=args.rectify))
    if args.out:
        write_rows(args.out, rows, perceiver)
    else:
        print("frame,stamp_ns,id,x,y,z")
        for r in rows:
            print(f"{r.frame},{r.stamp_ns},{r.id},{r.x!r},{r.y!r},{r.z!r}")
    rejected = ", ".join(f"{k} {v}" for k, v in perceiver.rejects.as_dict().items()) or "none"
    print(f"amphi perception: robot {rid}: {perceiver.cost.frames} frames, {len(rows)} detections, rejected: "
          f"{rejected}" + (f"; wrote {args.out}" if args.out else ""), file=sys.stderr)
    return 0


def bag_frames(bag: Path, sc: Scenario, rid: int, perceiver: Any, cals: Sequence[Any]) -> Iterator[Any]:
    """The robot's frames in a bag: its rigs' images grouped by header stamp (checked like the node's), in stamp
    order; a camera_info that disagrees with the calibration rejects that camera's images until one agrees."""
    from amphi_msgs_py import topics
    from amphi_msgs_py.camera import CAMERA_INFO_MISMATCH, camera_info_arrays, image_array
    from amphi_perception.detect import to_grey
    from amphi_perception.loop import info_matches
    from amphi_perception.perceiver import scenario_rigs
    from amphi_ros.bag import bag_info, read_messages

    if not (bag / "metadata.yaml").is_file():
        raise CliError(f"--bag {bag}: not a rosbag2 bag (no metadata.yaml)")
    rigs = scenario_rigs(sc, rid)
    cams = {topics.image_topic(rid, k, side): (k, s) for k in range(len(rigs))
            for s, side in enumerate(topics.CAMERA_SIDES)}
    infos = {topics.camera_info_topic(rid, k, side): (k, s) for k in range(len(rigs))
             for s, side in enumerate(topics.CAMERA_SIDES)}
    present = {t.name for t in bag_info(bag).topics}
    wanted = [t for t in (*cams, *infos) if t in present]
    if not any(t in present for t in cams):
        raise CliError(f"--bag {bag}: none of robot {rid}'s image topics ({', '.join(cams)})")
    ok = [[True, True] for _ in rigs]
    rejected = object()  # a camera's image of that stamp came and was rejected
    frames: dict[int, list[list[Any]]] = {}
    for m in read_messages(bag, wanted):
        if m.topic in infos:
            k, s = infos[m.topic]
            ok[k][s] = info_matches(camera_info_arrays(m.msg), (cals[k].left, cals[k].right)[s])
            if not ok[k][s]:
                perceiver.rejects.add(CAMERA_INFO_MISMATCH)
            continue
        k, s = cams[m.topic]
        msg: Any = m.msg  # a rosbags sensor_msgs/Image
        stamp = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
        reason, pixels = image_array(msg, topics.optical_frame(rid, k, topics.CAMERA_SIDES[s]),
                                     (rigs[k].width, rigs[k].height))
        if reason is None and not ok[k][s]:
            reason = CAMERA_INFO_MISMATCH
        slots = frames.setdefault(stamp, [[None, None] for _ in rigs])
        if reason is not None or pixels is None:
            perceiver.rejects.add(reason)
            slots[k][s] = rejected
        else:
            slots[k][s] = to_grey(pixels, msg.encoding)
        if all(v is not None for pair in slots for v in pair):  # every camera of that stamp is in: perceive it
            yield _bag_frame(stamp, frames.pop(stamp), rejected)
    for stamp in sorted(frames):  # the rest, with the pairs they have
        yield _bag_frame(stamp, frames[stamp], rejected)


def _bag_frame(stamp: int, slots: list[list[Any]], rejected: object) -> Any:
    from amphi_perception.offline import Frame

    usable = [None if a is None or b is None or a is rejected or b is rejected else (a, b) for a, b in slots]
    return Frame(str(stamp), stamp, usable)
