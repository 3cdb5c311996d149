"""EGESO-based sliding mode control of a single-link flexible manipulator."""
