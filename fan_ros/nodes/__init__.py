"""Thin nodes, one per executable: parameters, conversion, calling the core, publishing."""
