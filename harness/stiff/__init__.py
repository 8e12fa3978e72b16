"""Stiff and extreme ray-sphere test cases: seeded generators (``families``)."""
