"""Benchmarks: the centring study, the loop, the arm drivers, the learning."""
