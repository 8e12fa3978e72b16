"""Reference-validation harness for ray-sphere intersection and shading, with Mitsuba 3 as ground truth."""

__version__ = "0.1.0"
