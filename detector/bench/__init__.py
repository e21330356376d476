"""Benchmarks of ``faultbed bench``: the runner, its rows and timing tools."""
