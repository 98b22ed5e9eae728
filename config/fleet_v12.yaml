# Scale: 12 controlled robots open a V behind a static leader (robot 13, the main joint). The V is a tree of
# virtual links (β = 1 m, α = 45°, left arm side -1: robots 1-6, right arm side +1: robots 7-12). Robots 1, 4, 7
# and 10 are 8-eye: the front pair (1, 7) sees the leader and each other, 4 and 10 also see the robot behind
# them; every 2-eye robot faces the robot it follows (yaw 45° left arm, 135° right arm). Start: the V compressed
# to 0.7 scale, shifted by (-0.8, -1.2) m and jittered (generator seed 12), so that every follower keeps its
# predecessor in view while the V opens. Laplacian eigenvalues: 0, 0.382 (x2), 1 (x7), 2.618 (x2), 3.
name: fleet_v12
description: "Twelve robots (four 8-eye) open a V behind a static leader, built from virtual links"
duration: 60.0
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
  - {id: 1, type: eye8s, controlled: true, position: [-1.335, 6.377, 0.0], yaw: pi/4}   # L1
  - {id: 2, type: eye2s, controlled: true, position: [-1.840, 5.759, 0.0], yaw: pi/4}   # L2
  - {id: 3, type: eye2s, controlled: true, position: [-2.309, 5.272, 0.0], yaw: pi/4}   # L3
  - {id: 4, type: eye8s, controlled: true, position: [-2.753, 4.759, 0.0], yaw: pi/4}   # L4
  - {id: 5, type: eye2s, controlled: true, position: [-3.211, 4.382, 0.0], yaw: pi/4}   # L5
  - {id: 6, type: eye2s, controlled: true, position: [-3.849, 3.837, 0.0], yaw: pi/4}   # L6
  - {id: 7, type: eye8s, controlled: true, position: [-0.368, 6.266, 0.0], yaw: pi/4}   # R1
  - {id: 8, type: eye2s, controlled: true, position: [0.177, 5.803, 0.0], yaw: 3*pi/4}   # R2
  - {id: 9, type: eye2s, controlled: true, position: [0.680, 5.383, 0.0], yaw: 3*pi/4}   # R3
  - {id: 10, type: eye8s, controlled: true, position: [1.141, 4.770, 0.0], yaw: pi/4}   # R4
  - {id: 11, type: eye2s, controlled: true, position: [1.702, 4.397, 0.0], yaw: 3*pi/4}   # R5
  - {id: 12, type: eye2s, controlled: true, position: [2.237, 3.891, 0.0], yaw: 3*pi/4}   # R6
  - {id: 13, type: eye2s, controlled: false, position: [0.0, 8.0, 0.0], path: {kind: static}}   # the leader (V apex)
edges:
  - {head: 1, tail: 13}
  - {head: 7, tail: 13}
  - {head: 1, tail: 7}
  - {head: 7, tail: 1}
  - {head: 2, tail: 1}
  - {head: 3, tail: 2}
  - {head: 4, tail: 3}
  - {head: 5, tail: 4}
  - {head: 6, tail: 5}
  - {head: 8, tail: 7}
  - {head: 9, tail: 8}
  - {head: 10, tail: 9}
  - {head: 11, tail: 10}
  - {head: 12, tail: 11}
  - {head: 4, tail: 5}
  - {head: 10, tail: 11}
formation:
  main_joint: 13
  links:
    - {parent: 13, child: 1, beta: 1, alpha: pi/4, side: -1}
    - {parent: 1, child: 2, beta: 1, alpha: pi/4, side: -1}
    - {parent: 2, child: 3, beta: 1, alpha: pi/4, side: -1}
    - {parent: 3, child: 4, beta: 1, alpha: pi/4, side: -1}
    - {parent: 4, child: 5, beta: 1, alpha: pi/4, side: -1}
    - {parent: 5, child: 6, beta: 1, alpha: pi/4, side: -1}
    - {parent: 13, child: 7, beta: 1, alpha: pi/4, side: +1}
    - {parent: 7, child: 8, beta: 1, alpha: pi/4, side: +1}
    - {parent: 8, child: 9, beta: 1, alpha: pi/4, side: +1}
    - {parent: 9, child: 10, beta: 1, alpha: pi/4, side: +1}
    - {parent: 10, child: 11, beta: 1, alpha: pi/4, side: +1}
    - {parent: 11, child: 12, beta: 1, alpha: pi/4, side: +1}
