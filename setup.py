"""Ships the top-level ``schemas/`` and ``config/`` folders inside the wheel, as ``common/_data/schemas`` and
``common/_data/config`` (``common.data_files`` finds them there, or beside ``common/`` in a source tree).

Everything else about the distribution is in pyproject.toml; only this mapping needs code.
"""
from pathlib import Path

from setuptools import find_packages, setup

DATA_DIRS = {"common._data.schemas": "schemas", "common._data.config": "config"}
# each config sub-folder is a data package of its own, so setuptools copies it without warnings
DATA_PACKAGES = [*DATA_DIRS, *(f"common._data.config.{d.name}" for d in sorted(Path("config").iterdir()) if d.is_dir())]

setup(packages=find_packages(include=["common*", "services*"]) + DATA_PACKAGES, package_dir=DATA_DIRS)
