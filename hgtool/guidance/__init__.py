"""From the camera image to the guidance force: vision, divided force guidance, teleoperation mapping."""
