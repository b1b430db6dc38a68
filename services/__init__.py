"""The four services of the framework; each runs as its own process (``python -m services.NAME``)."""
