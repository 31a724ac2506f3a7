# Objects of the seven thesis classes spread over the two boards of the shelf.
scene: shelf
classes: [cube, sphere, lego_toy, teapot, cup, jug, bowl]
num_objects: 6
exact: false
repeats: true
layout: spread
upright: 0.7          # share of objects set upright; the rest rest as dropped (stable-pose probabilities)
min_gap: 0.02
random_arms: true
arm_in_view: 0.4     # share of samples with one arm reaching over the board (IK), as background
random_lights: true
camera: {width: 640, height: 480, fy: 429.6, near: 0.4, far: 7.0}
