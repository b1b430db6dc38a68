"""Benchmarks: each module is a script that prints a table (and, with --json, one JSON line) of what it measured."""
