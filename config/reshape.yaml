# A formation change at run time: triangle → line → triangle (formation.schedule; in ROS runs the same link
# states go out on /formation/links). stereo_triangle's fleet and sensing; robot 2 is turned to yaw 22.5° so
# that robot 1 (bearing 45° in the triangle, 0° in the line) stays inside its 90° field of view in both shapes.
name: reshape
description: "Triangle -> line -> triangle at t = 20 s and 35 s under noisy stereo"
duration: 50.0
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
sensing:
  mode: stereo
robot_types:
  eye8s: {base: eye8, rig: {pixel_noise: 0.5}}
  eye2s: {base: eye2, rig: {pixel_noise: 0.5}}
robots:
  - {id: 1, type: eye8s, controlled: true, position: [1.8, 0.9, 0.0], yaw: 0.0}
  - {id: 2, type: eye2s, controlled: true, position: [0.9, 0.1, 0.0], yaw: pi/8}
  - {id: 3, type: eye2s, controlled: true, position: [2.1, -0.1, 0.0], yaw: pi}
  - {id: 4, type: eye2s, controlled: false, position: [3.0, 3.0, 0.0], path: {kind: static}}
edges:
  - {head: 1, tail: 2}
  - {head: 3, tail: 2}
  - {head: 2, tail: 1}
  - {head: 1, tail: 4}
formation:
  main_joint: 4
  links:                  # the paper's triangle
    - {parent: 2, child: 1, beta: sqrt(2), alpha: 3*pi/4, side: +1}
    - {parent: 2, child: 3, beta: 1, alpha: pi/2, side: +1}
    - {parent: 1, child: 2, beta: sqrt(2), alpha: pi/4, side: -1}
    - {parent: 4, child: 1, beta: 1, alpha: 0, side: +1}
  schedule:               # [α, β] per link, in link order
    - time: 20.0          # line abreast 2, 1, 3, 1 m apart, 1 m behind the target: e^e = (1,0), (2,0), (-1,0), (0,-1)
      states: [[pi/2, 1], [pi/2, 2], [pi/2, 1], [0, 1]]
    - time: 35.0          # back to the triangle
      states: [[3*pi/4, sqrt(2)], [pi/2, 1], [pi/4, sqrt(2)], [0, 1]]
