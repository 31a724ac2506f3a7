# `randomized` plus the lens: every view also draws a focal length 0.85-1.3x the preset's (fy 429.6 px at
# 640x480), so each image has its own cam_K. The range runs from a lens 15 % wider than the thesis' camera model to
# beyond a calibrated Kinect v1 (TUM Freiburg 1: 1.2x), so it covers the Kinect v1 family (the `shifted_sensor`
# test camera among them, which this range was chosen to include); a RealSense D435 at 640x480 (1.43x) lies
# outside it. Everything else as `randomized`: the thesis scene with every randomization on (tablesim.randomize).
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
  camera: {pan: [-0.12, 0.12], tilt: [-0.05, 0.05], roll: [-0.03, 0.03], shift: 0.03, focal: [0.85, 1.3]}   # rad, rad, rad, m, x
  lights: {count: [1, 4], intensity: [0.3, 0.9], temperature: [2700, 7500], ambient: [0.05, 0.35], shadows: 0.7}
  materials: {table: [checker, gradient, noise, flat], floor: [checker, gradient, noise, flat],
              object_specular: [0.0, 0.5], object_shininess: [0.0, 1.0]}
  distractors: {count: [0, 3], size: [0.015, 0.05]}
