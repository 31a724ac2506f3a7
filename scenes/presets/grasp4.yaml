# The boundary-detection paper's four-class grasping set (two boxes, cup, cylinder), placed close
# together as for grasping, up to 6 objects with repeats.
scene: table
classes: [box, cup, cylinder, box_small]
num_objects: 6
exact: false
repeats: true
layout: clutter
cluster_radius: 0.14
tilted_fraction: 0.0
upright: 0.6          # share of objects set upright (boxes, cups, cylinders standing, as for grasping)
random_arms: true
arm_in_view: 0.4     # share of samples with one arm reaching over the board (IK), as background
random_lights: true
camera: {width: 640, height: 480, fy: 429.6, near: 0.4, far: 7.0}
