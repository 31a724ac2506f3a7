# A second, harder shifted test set for the randomization experiment (tools/randomization_gain.py --shifted
# shifted_far), defined before it was measured: every randomized axis beyond the ranges both training presets
# (thesis, randomized) draw from. The head turned further and the camera tilted, rolled and shifted more than
# `randomized` does, another K (shorter focal length, off-centre), dim very warm light from 3-4 lamps with little
# ambient, noise textures on table and floor, glossier objects, and 2-4 distractors. The thesis' objects and layout.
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
camera: {width: 640, height: 480, fx: 400.0, fy: 405.0, cx: 310.0, cy: 250.0, near: 0.4, far: 7.0}
randomize:
  camera: {pan: [0.15, 0.2], tilt: [0.06, 0.09], roll: [0.04, 0.06], shift: 0.04}
  lights: {count: [3, 4], intensity: [0.25, 0.45], temperature: [1900, 2400], ambient: [0.02, 0.05], shadows: 1.0}
  materials: {table: [noise], floor: [noise], object_specular: [0.6, 0.9], object_shininess: [0.5, 1.0]}
  distractors: {count: [2, 4], size: [0.02, 0.06]}
