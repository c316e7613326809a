"""Benchmarks: each ``bench/<name>.py`` with a ``main() -> str`` returns its BENCHMARKS.md section.

Run them all with ``make bench`` (``python -m bench``) or some with ``python -m bench world``.
"""
