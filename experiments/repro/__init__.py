"""Standalone reproducers of upstream bugs, small enough for a report (see docs/RELIABILITY.md)."""
