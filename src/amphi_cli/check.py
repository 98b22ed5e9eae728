"""``amphi check SCENARIO``: validate, print the graph, L's eigenvalues, the γ bounds, the linkage residual."""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING

from amphi_cli.common import load
from amphi_cli.main import EXIT_WARNINGS

if TYPE_CHECKING:
    from amphi_formation.scenario import Scenario

PRINT_MATRIX_MAX = 20  # robots: L and every eigenvalue are printed up to this size, a summary above
PRINT_EDGES_MAX = 100  # edges listed; the rest counted
PRINT_IDS_MAX = 12  # root ids listed


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "check", help="validate a scenario and print its graph, eigenvalues and γ bound",
        description="Validate SCENARIO as simulate and run would (exit 2 and one line naming the field if it is "
                    "invalid), print its graph, L's eigenvalues and the γ bounds, and warn (lines starting "
                    "'warning:' on stderr) about what is valid but will not work as intended.")
    p.add_argument("scenario", help="scenario YAML file")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a scenario key")
    p.add_argument("--strict", action="store_true",
                   help=f"exit {EXIT_WARNINGS} (instead of 0) when check printed a warning")
    p.set_defaults(func=run)


def _ids(ids: list[int]) -> str:
    shown = ", ".join(map(str, ids[:PRINT_IDS_MAX]))
    return shown + (f", … ({len(ids)} robots)" if len(ids) > PRINT_IDS_MAX else "")


def _complex(z: complex) -> str:
    return f"{z.real:.3f}" if abs(z.imag) < 1e-12 else f"{z.real:.3f}{z.imag:+.3f}j"


def _spectrum(sc: Scenario) -> list[str]:
    """L and its eigenvalues: in full up to PRINT_MATRIX_MAX robots, else their size and a summary."""
    g = sc.graph
    eig = g.eigenvalues
    if sc.n <= PRINT_MATRIX_MAX:
        lines = ["Laplacian L = D̄ Dᵀ:"]
        lines += ["  " + " ".join(f"{x:+5.1f}" for x in row) for row in g.laplacian]
        return [*lines, f"eigenvalues of L: {', '.join(_complex(z) for z in eig)}"]
    nonzeros = sc.m + len(set(g.heads))
    smallest = ", ".join(f"{z.real:.4g}" if abs(z.imag) < 1e-12 else f"{z.real:.4g}{z.imag:+.4g}j"
                         for z in eig[:min(8, len(eig) - 1)])
    return [f"Laplacian L = D̄ Dᵀ: {sc.n} x {sc.n}, {nonzeros} nonzeros (printed up to {PRINT_MATRIX_MAX} robots)",
            f"eigenvalues of L ({g.spectrum_note}): smallest real parts {smallest}; largest real part "
            f"{eig.real.max():.4g}"]


def describe(sc: Scenario) -> str:
    """The text ``check`` prints."""
    import numpy as np  # imported here: `amphi check --help` loads no numpy

    g = sc.graph
    lines = [f"scenario {sc.name}: {sc.n} robots ({len(sc.controlled)} controlled), {sc.m} edges, "
             f"{sc.samples} samples of {sc.dt:g} s, sensing {sc.sensing.mode}, trigger {sc.trigger.name}", "",
             "edges (head <- tail, sensed by; target e^e in metres):"]
    targets = sc.target_edges()
    for l, (e, v) in enumerate(zip(sc.edges[:PRINT_EDGES_MAX], targets, strict=False)):
        lines.append(f"  {l + 1:>3}: {e.head} <- {e.tail}  sensed by {e.sensed_by}  "
                     f"e^e = ({v[0]:+.3f}, {v[1]:+.3f}, {v[2]:+.3f})")
    if sc.m > PRINT_EDGES_MAX:
        lines.append(f"  … and {sc.m - PRINT_EDGES_MAX} more edges")
    roots = [sc.ids[r] for r in g.roots()]
    lines += ["", f"directed spanning tree: yes (roots: {_ids(roots)})", *_spectrum(sc),
              f"gamma bound (omega*min Re(lambda_i>=2), the slowest mode): {g.gamma_bound(sc.omega):.3f} 1/s",
              f"gamma bound as printed in the paper (max Re(lambda_i>=2)/2; for comparison, not checked): "
              f"{g.gamma_bound_printed():.3f} 1/s",
              f"gamma = {sc.trigger.decay_rate:g} 1/s" if sc.trigger.decay_rate is not None
              else f"policy {sc.trigger.name} has no gamma"]
    residual, _ = sc.linkage_residual()
    lines.append(f"linkage consistency residual: {residual:.2e} m")
    if sc.sensing.spec.rig_bounded:
        for rtype in sorted({r.type for r in sc.robots}):
            rigs = sc.rigs(rtype)
            fovs = ", ".join(f"yaw {np.degrees(r.yaw_offset):.0f}° hfov {np.degrees(r.hfov):.0f}°" for r in rigs)
            lines.append(f"robot type {rtype}: {len(rigs)} stereo rig(s): {fovs}")
    if sc.sensing.spec.images:
        lines.append(_images_line(sc))
    if sc.command_deadband:
        lines.append(f"actuation: commands held within a {1000 * sc.command_deadband:g} mm/s deadband, except at "
                     "events, safety-filter changes and along the APF's repulsion (docs/design.md §21.1)")
    return "\n".join(lines)


def _images_line(sc: Scenario) -> str:
    """Image sensing's settings as the run applies them (docs/design.md §20)."""
    from amphi_formation.sensing.images import ImagingOptions, frame_samples, max_marker_size

    o = ImagingOptions.of(sc.sensing)
    frames = frame_samples(o.camera_rate, sc.dt, sc.samples)
    size = o.marker_size or max_marker_size(sc.apf.r, o.marker_panels, o.marker_dictionary)
    return (f"images: {o.profile} profile, {o.encoding}, {o.camera_rate:g} Hz camera ({len(frames)} frames in "
            f"{sc.samples} samples, the last measurement held between them), noise {o.noise:g} DN, blur "
            f"{o.blur:g} px; markers DICT_{o.marker_dictionary} (id = robot id), {100 * size:.2f} cm on "
            f"{o.marker_panels} panels around the equator + top + bottom")


def run(args: argparse.Namespace) -> int:
    from amphi_formation.scenario import gamma_warning, sightline_warnings  # imported here: --help needs no numpy

    sc = load(args.scenario, args.set)
    print(describe(sc))
    notes = [*sc.warnings, *sightline_warnings(sc)]
    why = gamma_warning(sc)
    if why:
        opt = "opted in by the scenario" if sc.allow_gamma_above_bound else \
            "simulate/run refuse it without --allow-gamma-above-bound"
        notes.append(f"trigger.gamma {why} ({opt})")
    for note in notes:
        print(f"warning: {note}", file=sys.stderr)
    return EXIT_WARNINGS if notes and args.strict else 0
