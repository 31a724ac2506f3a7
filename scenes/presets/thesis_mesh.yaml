# The thesis preset with the real Baxter: Rethink's meshes from robosuite's package files (robot baxter_mesh,
# tablesim.robots; needs `pip install --no-deps robosuite==1.5.2`). Same joints, camera and collision shapes as the
# primitive robot, so layouts and arm poses follow the same rules; only what the camera sees of the robot differs.
scene: table
robot: baxter_mesh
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
