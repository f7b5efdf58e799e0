"""Benchmarks: episode runner, metrics, the Table I reproduction and its CLI (hipbi-bench)."""
