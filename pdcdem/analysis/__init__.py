"""Diagnostics computed from a running simulation: impact traces, binned profiles."""
