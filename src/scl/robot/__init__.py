"""The robot's own model: knowledge both sides of the boundary may have (the shared base).

A real UR5e cell knows these facts about itself without a simulator: the manufacturer's DH
table and joint limits, its tool's geometry, its kinematics, how it times a motion and where
its home pose is. The world side (``scl.sim.robot``) builds its PyBullet-driven arm on them;
the robot side (``scl.execution``) plans with them.

* :mod:`~scl.robot.ur5e_model` — the model's facts (DH table, tool specs), numpy forward
  kinematics, the URDF text.
* :mod:`~scl.robot.kinematics` — closed-form inverse kinematics (8 solutions), pose errors.
* :mod:`~scl.robot.motion` — the home pose, the motion settings and the trapezoidal timing.
* :mod:`~scl.robot.model` — :class:`~scl.robot.model.UR5eModel`: one arm at its base, its
  forward and inverse kinematics and trajectory planners (no physics, no encoders).
* :mod:`~scl.robot.body` — :class:`~scl.robot.body.ArmBody`: that model loaded as a body into
  a PyBullet client the caller owns (a shadow copy for bounding boxes and collision checks).
"""
