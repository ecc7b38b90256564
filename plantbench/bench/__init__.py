"""Benchmark layer: the Method protocol, the method registry, the eval harness, run records."""
