"""Where the shipped data folders (``schemas/``, ``config/``) are, in a source tree and in an installed wheel.

The wheel carries them as ``common/_data/<name>`` (see setup.py); a checkout or an editable install has them
at the top of the repository, beside ``common/``.
"""
from __future__ import annotations

from pathlib import Path

_HERE = Path(__file__).resolve().parent


def data_dir(name: str) -> Path:
    """The shipped folder ``name`` (``"schemas"`` or ``"config"``); FileNotFoundError if neither layout has it."""
    for candidate in (_HERE / "_data" / name, _HERE.parent / name):
        if candidate.is_dir():
            return candidate
    raise FileNotFoundError(f"the {name}/ folder is missing from this installation (looked in {_HERE / '_data'} "
                            f"and {_HERE.parent})")
