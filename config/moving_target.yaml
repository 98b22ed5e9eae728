# stereo_triangle's fleet behind a moving target, with the noise-aware trigger of the study. The steady tracking
# lag and the velocity feed-forward are measured in docs/study/scenarios.md.
#   constant velocity (this file):  amphi simulate config/moving_target.yaml [--set feedforward.mode=all]
#   turning path (radius 3 m, 0.15 m/s, 115° in 40 s):
#     amphi simulate config/moving_target.yaml \
#       --set 'robots[3].path={kind: circle, center: [3.0, 6.0, 0.0], angular_speed: 0.05}'
name: moving_target
description: "stereo_triangle's fleet tracking a target that moves at 0.15 m/s"
duration: 40.0
dt: 0.05
seed: 0
omega: 0.9
u_max: 0.6
trigger:
  policy: stereo_dynamic  # Girard-type dynamic trigger over c0 + k·√2·κ·ρ + σe^{-γt} (docs/study/triggers.md)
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
sensing:
  mode: stereo
robot_types:
  eye8s: {base: eye8, rig: {pixel_noise: 0.5}}
  eye2s: {base: eye2, rig: {pixel_noise: 0.5}}
robots:                   # the formation keeps its orientation, so the bearings of stereo_triangle stay valid
  - {id: 1, type: eye8s, controlled: true, position: [1.8, 0.9, 0.0], yaw: 0.0}
  - {id: 2, type: eye2s, controlled: true, position: [0.9, 0.1, 0.0], yaw: pi/4}
  - {id: 3, type: eye2s, controlled: true, position: [2.1, -0.1, 0.0], yaw: pi}
  - {id: 4, type: eye2s, controlled: false, position: [3.0, 3.0, 0.0], path: {kind: linear, velocity: [0.15, 0.0, 0.0]}}
edges:
  - {head: 1, tail: 2}
  - {head: 3, tail: 2}
  - {head: 2, tail: 1}
  - {head: 1, tail: 4}
formation:
  main_joint: 4
  links:
    - {parent: 2, child: 1, beta: sqrt(2), alpha: 3*pi/4, side: +1}
    - {parent: 2, child: 3, beta: 1, alpha: pi/2, side: +1}
    - {parent: 1, child: 2, beta: sqrt(2), alpha: pi/4, side: -1}
    - {parent: 4, child: 1, beta: 1, alpha: 0, side: +1}
# Velocity feed-forward (FleetController): each robot estimates the velocity of the tails it heads and senses
# from successive measurements of those edges (α-β filter with time constant tau on the tail's position in the
# robot's dead-reckoned frame) and adds it to its command, latched at its update samples (so commands still
# change only on events). mode: none (the paper) | targets (scripted tails only) | all (every sensed tail).
feedforward:
  mode: none
  tau: 1.0                # s
