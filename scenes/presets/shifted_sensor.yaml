# A shifted test set for the randomization experiment (tools/randomization_gain.py): the `shifted` scenes seen
# by a real Kinect v1 instead of the thesis' camera model -- the intrinsics of the TUM RGB-D 'Freiburg 1' Kinect
# (camera model kinect_v1_tum_fr1: fx 517.3, fy 516.5 px at 640x480, a 20 % longer focal length than the
# thesis' fy 429.6, so every object is 20 % larger in the image at the same distance), with the thesis' depth
# range kept (the Kinect's 0.8 m near plane would clip the nearest table edge). Written before it was measured.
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
camera: {width: 640, height: 480, fx: 517.3, fy: 516.5, cx: 318.6, cy: 255.3, near: 0.4, far: 7.0}
randomize:
  camera: {pan: [0.05, 0.08], tilt: [0.0, 0.02], roll: [0.0, 0.0], shift: 0.0}
  lights: {count: [2, 3], intensity: [0.5, 0.9], temperature: [2300, 2800], ambient: [0.1, 0.2], shadows: 1.0}
  materials: {table: [checker], floor: [checker]}
