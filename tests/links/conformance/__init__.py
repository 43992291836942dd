"""Conformance suites: one per seam, which every backend passes unchanged."""
