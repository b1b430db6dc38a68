"""Shared library of the footstep planning framework: data model, messaging, plugins, parameters."""
