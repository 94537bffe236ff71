"""Recordings: MCAP files with a fixed set of topics (see ``schemas``)."""
