"""Robots built in code (no downloaded assets)."""
