"""Benchmarks of the simulator, the causal agent and retry policies (run as scripts)."""
