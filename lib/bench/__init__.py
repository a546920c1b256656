"""Benchmarks that print numbers (``python -m lib bench data|sim|models``).

Each module defines ``main(args) -> int``; the command itself is :mod:`lib.cli.bench`.
"""
