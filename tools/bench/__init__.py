"""Benchmarks behind ``fsnet bench ...``: each prints its figures and can write them as flat JSON."""
