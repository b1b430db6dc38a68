"""docs/security.md stays true: its access table is the one the router enforces, and the README links it."""
from __future__ import annotations

from pathlib import Path

from common.security import acl

ROOT = Path(__file__).resolve().parents[2]


def test_the_documented_access_table_is_the_generated_one():
    text = (ROOT / "docs" / "security.md").read_text()
    start = text.index("-->", text.index("<!-- access table")) + 3
    end = text.index("<!-- end of access table -->")
    assert text[start:end].strip() == acl.table_markdown(), \
        "docs/security.md's table is stale: paste the output of `footstep secure table`"


def test_readme_links_the_security_guide():
    assert "docs/security.md" in (ROOT / "README.md").read_text()
