"""Fault-injection suite: one loopback mission per fault (see scenarios.py)."""
