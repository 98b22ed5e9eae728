# crossing_eye2.yaml with the eye2 rig's pixel noise (0.5 px) and quantization (1 px): the robots each face the
# anchor they follow (robot 5), so each sees a 90° wedge towards (0, 5) only; robots 1 and 2 never see each other.
# The APF alone here (safety.filter: none); --set safety.filter=cbf for the safety filter (docs/study/safety.md).
# The study's best setting for it (chosen on seeds 100-399; still 1 of those 300 seeds within 2r, and a lower
# driving-frequency reduction: every loss and return of the anchor is an event):
#   --set safety.filter=cbf --set heading.control=true --set heading.look_ahead=true --set heading.max_rate=2.0
#   --set safety.memory=4.0 --set lost_edges.after=0.05
name: crossing_eye2_noisy
description: "The crossing with 2-eye robots that face their anchor, with 0.5 px pixel noise and 1 px quantization"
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
  mode: stereo
robot_types:
  eye2c: {base: eye2, rig: {pixel_noise: 0.5, quantization: 1.0}}   # one forward rig, 90°, the eye2 noise
robots:
  - {id: 1, type: eye2c, controlled: true, position: [-2.0, 0.0, 0.0], yaw: 1.1902899}
  - {id: 2, type: eye2c, controlled: true, position: [2.0, 0.1, 0.0], yaw: 1.9583201}
  - {id: 3, type: eye2c, controlled: true, position: [0.0, -2.2, 0.0], yaw: pi/2}
  - {id: 4, type: eye2c, controlled: true, position: [-0.1, 2.2, 0.0], yaw: 1.5350972}
  - {id: 5, type: eye2c, controlled: false, position: [0.0, 5.0, 0.0], path: {kind: static}}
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
