# A shifted test set for the randomization experiment (tools/randomization_gain.py): the thesis' objects and
# layout seen by another camera (fx != fy, the principal point off the centre), the head turned to one side,
# warm lamp light from 2-3 lights, and table and floor textures of one kind (checker) in colours drawn at
# random. No training preset draws this combination.
scene: table
classes: [cube, sphere, lego_toy, teapot, cup, jug, bowl]
num_objects: 7
exact: false
repeats: false
layout: spread
upright: 0.5
min_gap: 0.02
random_arms: true
arm_in_view: 0.4
random_lights: true
max_redraws: 60
camera: {width: 640, height: 480, fx: 445.0, fy: 452.0, cx: 331.0, cy: 247.0, near: 0.4, far: 7.0}
randomize:
  camera: {pan: [0.05, 0.08], tilt: [0.0, 0.02], roll: [0.0, 0.0], shift: 0.0}
  lights: {count: [2, 3], intensity: [0.5, 0.9], temperature: [2300, 2800], ambient: [0.1, 0.2], shadows: 1.0}
  materials: {table: [checker], floor: [checker]}
