"""Tuning (filled in below)."""
