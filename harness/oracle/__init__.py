"""The exact oracle: who is right when two intersectors disagree."""

from harness.oracle.exact import OracleResult, exact_intersect, root_pairs, sphere_roots

__all__ = ["OracleResult", "exact_intersect", "root_pairs", "sphere_roots"]
