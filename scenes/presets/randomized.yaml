# The thesis scene with every randomization on (tablesim.randomize): the head turned and the camera tilted and
# shifted on its mount, 1-4 lights of random direction, colour temperature and intensity, procedural textures on
# the table and floor, a specular/shininess finish per object, and up to three unlabelled distractor primitives
# among the objects. Object classes, counts and hues follow the thesis preset.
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
camera: {width: 640, height: 480, fy: 429.6, near: 0.4, far: 7.0}
randomize:
  camera: {pan: [-0.12, 0.12], tilt: [-0.05, 0.05], roll: [-0.03, 0.03], shift: 0.03}   # rad, rad, rad, m
  lights: {count: [1, 4], intensity: [0.3, 0.9], temperature: [2700, 7500], ambient: [0.05, 0.35], shadows: 0.7}
  materials: {table: [checker, gradient, noise, flat], floor: [checker, gradient, noise, flat],
              object_specular: [0.0, 0.5], object_shininess: [0.0, 1.0]}
  distractors: {count: [0, 3], size: [0.015, 0.05]}
