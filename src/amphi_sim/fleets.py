"""Synthetic large fleets for benchmarks and scale tests: valid scenarios of any size, built in code.

``grid_fleet(n)`` places n robots on a square-ish grid (the target formation), hangs them from robot 1 by a tree
(``comb``: down the first column, then along each row) or a serpentine ``chain`` of virtual links, and gives the
graph one edge per link (head = child, tail = parent), so the graph is a directed spanning tree rooted at the main
joint. Robots start at their grid point plus a seeded random offset and heading. The scenario goes through the
same validation as a YAML file (``from_dict``), and ``grid_fleet_dict`` returns the raw mapping (e.g. to write it
as YAML).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from amphi_formation.scenario import Scenario, from_dict

SHAPES = ("comb", "chain")


def _cells(n: int, columns: int, shape: str) -> list[tuple[int, int]]:
    """(row, column) of each robot: row-major (comb) or serpentine (chain, so that robot s+1 is next to s)."""
    cells = [(s // columns, s % columns) for s in range(n)]
    if shape == "chain":
        cells = [(r, c if r % 2 == 0 else columns - 1 - c) for r, c in cells]
    return cells


def _links(n: int, columns: int, shape: str) -> list[tuple[int, int]]:
    """(parent, child) robot indices: comb = down the first column, then along each row; chain = s -> s+1."""
    if shape == "chain":
        return [(s, s + 1) for s in range(n - 1)]
    return [(s - columns if s % columns == 0 else s - 1, s) for s in range(1, n)]


def grid_fleet_dict(n: int, *, spacing: float = 1.0, columns: int | None = None, shape: str = "comb",
                    jitter: float = 0.2, seed: int = 0, duration: float = 40.0, dt: float = 0.01,
                    trigger: dict[str, Any] | None = None, apf: dict[str, Any] | None = None,
                    omega: float = 0.9, remote_every: int = 0, name: str | None = None) -> dict[str, Any]:
    """The raw scenario mapping of ``grid_fleet`` (same arguments)."""
    if n < 2:
        raise ValueError(f"n: a fleet needs at least 2 robots, got {n}")
    if shape not in SHAPES:
        raise ValueError(f"shape: must be one of {', '.join(SHAPES)}, got {shape!r}")
    columns = columns or math.ceil(math.sqrt(n))
    apf = {"variant": "printed", "eta": 0.05, "r": 0.15, "d0": 0.6, **(apf or {})}
    # Each robot starts within jitter·√2 of its grid point (offsets in x and y), so neighbours never overlap.
    if spacing - 2 * math.sqrt(2) * jitter <= 2 * apf["r"]:
        raise ValueError(f"jitter: {jitter:g} m lets neighbours {spacing:g} m apart overlap (r = {apf['r']:g} m)")
    rng = np.random.default_rng(seed)
    cells = _cells(n, columns, shape)
    grid = [(spacing * c, -spacing * r) for r, c in cells]
    offsets = rng.uniform(-jitter, jitter, (n, 2))
    yaws = rng.uniform(-math.pi, math.pi, n)
    robots = [{"id": s + 1, "type": "eye8", "controlled": True,
               "position": [float(x + dx), float(y + dy), 0.0], "yaw": float(yaw)}
              for s, ((x, y), (dx, dy), yaw) in enumerate(zip(grid, offsets, yaws, strict=True))]
    links, edges = [], []
    for k, (parent, child) in enumerate(_links(n, columns, shape)):
        (rp, cp), (rc, cc) = cells[parent], cells[child]
        if rc == rp:  # child one column to the right (+x) or left (-x) of its parent: alpha = pi/2, side ±1
            links.append({"parent": parent + 1, "child": child + 1, "alpha": math.pi / 2, "beta": spacing,
                          "side": 1.0 if cc > cp else -1.0})
        else:  # child one row below (-y): alpha = 0
            links.append({"parent": parent + 1, "child": child + 1, "alpha": 0.0, "beta": spacing, "side": 1.0})
        # every remote_every-th edge is measured by its tail (sent over the network to the head)
        sensed_by = parent + 1 if remote_every and k % remote_every == remote_every - 1 else child + 1
        edges.append({"head": child + 1, "tail": parent + 1, "sensed_by": sensed_by})
    return {
        "name": name or f"grid{n}_{shape}",
        "description": f"synthetic {n}-robot grid fleet ({shape} of links, spanning-tree graph)",
        "duration": duration, "dt": dt, "seed": seed, "omega": omega,
        "trigger": {"policy": "exponential", "sigma": 0.2, "gamma": 0.15, **(trigger or {})},
        "apf": apf, "sensing": {"mode": "ideal"},
        "robots": robots, "edges": edges,
        "formation": {"main_joint": 1, "links": links},
    }


def grid_fleet(n: int, **kwargs: Any) -> Scenario:
    """A valid n-robot scenario: grid formation, tree/chain of links, spanning-tree graph, ideal sensing.

    Keyword arguments (see ``grid_fleet_dict``): ``spacing`` (m, 1.0), ``columns`` (⌈√n⌉), ``shape``
    (``comb`` | ``chain``), ``jitter`` (m, initial offset per axis, 0.2), ``seed``, ``duration`` (s, 40),
    ``dt`` (s, 0.01), ``trigger`` / ``apf`` (overrides of the paper_tuned values), ``omega`` (0.9),
    ``remote_every`` (every k-th edge sensed by its tail; 0 = none), ``name``.
    """
    return from_dict(grid_fleet_dict(n, **kwargs))
