"""Test and benchmark harness, not installed with rths: fault injection and network namespaces."""
