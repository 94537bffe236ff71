"""hgtool: haptically guided teleoperation, and learning manipulation tasks from it."""

__version__ = "0.1.0"
