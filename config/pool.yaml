# A pool: three 8-eye robots follow a leader (robot 4, scripted, 0.15 m/s along the pool's centre line) in a V past
# two buoys, one in the lane of robot 1 and one in the lane of robot 2, inside four walls (9 m x 3.5 m, 0.1 m
# thick). The APF only knows robots; the safety filter (safety.filter: cbf) also keeps every robot r + margin off
# the buoys and walls, which it knows from this file and its own dead reckoning. Compare --set safety.filter=none:
# robots 1 and 2 drive through the buoys. Noisy stereo (0.5 px) as in moving_target.yaml; the leader's velocity
# is fed forward so the V keeps up with it.
name: pool
description: "Three robots follow a leader through a pool with walls and two buoys; a safety filter keeps them off"
duration: 40.0
dt: 0.05
seed: 0
omega: 0.9
u_max: 0.6
trigger:
  policy: stereo_dynamic
  sigma: 0.5
  gamma: 0.15
  c0: 0.0
  noise_k: 1.0
  theta: 0.1
  eta_decay: 1.0
apf:
  variant: continuous
  eta: 0.05
  r: 0.15
  d0: 0.6
safety:
  filter: cbf
  margin: 0.05            # m: kept beyond contact (2r between robots, r from a buoy's or wall's surface)
  gamma: 4.0              # 1/s: a barrier may shrink at most at this rate
  memory: 2.0             # s: a robot out of view is predicted forward this long
  tau: 0.25               # s: velocity estimate of the robots seen
  range: 2.0              # m: farther robots and obstacles are ignored
  reacquire: 0.5          # s: a robot seen again after longer out of view restarts its track's position
sensing:
  mode: stereo
robot_types:
  eye8s: {base: eye8, rig: {pixel_noise: 0.5}}
obstacles:
  - {kind: wall, from: [0.0, 0.0, 0.0], to: [9.0, 0.0, 0.0], thickness: 0.1}    # south
  - {kind: wall, from: [9.0, 0.0, 0.0], to: [9.0, 3.5, 0.0], thickness: 0.1}    # east
  - {kind: wall, from: [9.0, 3.5, 0.0], to: [0.0, 3.5, 0.0], thickness: 0.1}    # north
  - {kind: wall, from: [0.0, 3.5, 0.0], to: [0.0, 0.0, 0.0], thickness: 0.1}    # west
  - {kind: circle, center: [4.2, 2.42, 0.0], radius: 0.25}    # buoy A, in robot 1's lane (y = 2.35)
  - {kind: circle, center: [5.6, 1.08, 0.0], radius: 0.25}    # buoy B, in robot 2's lane (y = 1.15)
robots:
  - {id: 1, type: eye8s, controlled: true, position: [1.3, 2.6, 0.0]}
  - {id: 2, type: eye8s, controlled: true, position: [1.5, 0.9, 0.0]}
  - {id: 3, type: eye8s, controlled: true, position: [0.6, 1.6, 0.0]}
  - {id: 4, type: eye8s, controlled: false, position: [2.4, 1.75, 0.0], path: {kind: linear, velocity: [0.15, 0.0, 0.0]}}
edges:
  - {head: 1, tail: 4}
  - {head: 2, tail: 4}
  - {head: 3, tail: 1}
  - {head: 3, tail: 2}
formation:
  main_joint: 4
  links:                  # a V behind the leader: robot 1 at (-0.8, +0.6), robot 2 at (-0.8, -0.6), robot 3 at (-1.6, 0)
    - {parent: 4, child: 1, beta: 1, alpha: 2.2142974355881813, side: -1}
    - {parent: 4, child: 2, beta: 1, alpha: 0.9272952180016122, side: -1}
    - {parent: 1, child: 3, beta: 1, alpha: 0.9272952180016122, side: -1}
    - {parent: 2, child: 3, beta: 1, alpha: 2.2142974355881813, side: -1}
feedforward:
  mode: all
  tau: 1.0
