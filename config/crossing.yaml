# Robots start on each other's paths: 1 and 2 swap along x, 3 and 4 along y, all through the centre at about the
# same time (0.1 m lateral offsets, so no pair is exactly head-on and nobody stalls). Each robot is tied only to a
# static anchor (edges i <- 5), so it drives straight at its slot and the APF alone keeps them apart.
# Compare: --set apf.variant=printed (collides at this η), --set apf.variant="'off'" (YAML reads a bare off as
# false); docs/study/scenarios.md lists min distances for η = 0.05 .. 1.
name: crossing
description: "Two pairs of robots swap places through a common centre: the APF alone keeps them apart"
duration: 30.0
dt: 0.05
seed: 0
omega: 0.9
u_max: 0.6
trigger:
  policy: exponential
  sigma: 0.5
  gamma: 0.15
apf:
  variant: continuous
  eta: 0.5               # with ω = 0.9 only 10 % of the command is APF: η = 0.05 is too weak here
  r: 0.15
  d0: 0.6
sensing:
  mode: ideal             # 360°, exact: the outcome is the APF's, not the sensing's
robots:
  - {id: 1, type: eye8, controlled: true, position: [-2.0, 0.0, 0.0]}
  - {id: 2, type: eye8, controlled: true, position: [2.0, 0.1, 0.0]}
  - {id: 3, type: eye8, controlled: true, position: [0.0, -2.2, 0.0]}
  - {id: 4, type: eye8, controlled: true, position: [-0.1, 2.2, 0.0]}
  - {id: 5, type: eye8, controlled: false, position: [0.0, 5.0, 0.0], path: {kind: static}}
edges:
  - {head: 1, tail: 5}
  - {head: 2, tail: 5}
  - {head: 3, tail: 5}
  - {head: 4, tail: 5}
formation:
  main_joint: 5
  links:
    # child = parent + (side·β·sin α, -β·cos α): each robot's slot is where another one starts
    - {parent: 5, child: 1, beta: 5.385165, alpha: 0.380506, side: +1}   # slot (2.0, 0.0): robot 2's start
    - {parent: 5, child: 2, beta: 5.292447, alpha: -0.387524, side: +1}  # slot (-2.0, 0.1): robot 1's start
    - {parent: 5, child: 3, beta: 2.801785, alpha: -0.035699, side: +1}  # slot (-0.1, 2.2): robot 4's start
    - {parent: 5, child: 4, beta: 7.2, alpha: 0.0, side: +1}             # slot (0.0, -2.2): robot 3's start
