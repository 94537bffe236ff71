"""The simulated rig: arm, eye-in-hand camera, force-feedback joystick and a model of the person."""
