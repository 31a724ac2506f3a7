# The boundary-detection paper's harsh cases: objects close together, touching, leaning on and
# occluding each other from the camera. Classes may repeat.
scene: table
classes: [cube, sphere, lego_toy, teapot, cup, jug, bowl, box, cylinder, box_small]
num_objects: 7
exact: true
repeats: true
layout: clutter
cluster_radius: 0.11  # m, half-length of the cluster along the camera's viewing direction
tilted_fraction: 0.3  # share of objects dropped in a random orientation so they lean
upright: 0.3          # share of the untilted objects set upright; the rest rest as dropped
random_arms: true
arm_in_view: 0.4     # share of samples with one arm reaching over the board (IK), as background
random_lights: true
camera: {width: 640, height: 480, fy: 429.6, near: 0.4, far: 7.0}
