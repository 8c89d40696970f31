"""sim stage of the scl pipeline: the PyBullet world, cameras, sensors and the robot cell."""
