"""Faithful ports of published ray-sphere routines, as plugin intersectors (see each module's docstring)."""
