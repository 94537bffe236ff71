"""Devices: the camera, the force-feedback joystick and the arm, behind small protocols."""
