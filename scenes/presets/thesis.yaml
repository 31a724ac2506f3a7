# The thesis' dataset (Sec. 4.1.1): up to 7 objects of its seven classes, each class at most once,
# spread on the table without overlaps, arms in random poses as background, unique hues.
scene: table
classes: [cube, sphere, lego_toy, teapot, cup, jug, bowl]
num_objects: 7
exact: false          # draw 1..num_objects objects per sample
repeats: false        # each class at most once per sample
layout: spread
upright: 0.5          # share of objects set upright; the rest rest as dropped (stable-pose probabilities)
min_gap: 0.02         # m between object footprints
random_arms: true
arm_in_view: 0.4     # share of samples with one arm reaching over the board (IK), as background
random_lights: true
camera: {width: 640, height: 480, fy: 429.6, near: 0.4, far: 7.0}
