"""Every message that travels on a published key has a schema, and the key-space doc is current."""
import importlib.util
import subprocess
import sys

from common.runtime.keyspace import KEYS
from tests.procs import ROOT


def _gen():
    spec = importlib.util.spec_from_file_location("gen_keyspace_doc", ROOT / "scripts" / "gen_keyspace_doc.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_every_published_key_has_a_payload_schema():
    gen = _gen()
    schemas = gen.load_schemas()
    published = [k for k in KEYS if k.kind in ("publisher", "subscriber", "bridge", "publisher + queryable")]
    missing = [k.suffix for k in published if not gen.payload_schemas(k.suffix, schemas)]
    assert not missing, f"published keys without a schema in schemas/: {missing}"


def test_keyspace_doc_is_generated_from_the_table():
    r = subprocess.run([sys.executable, "scripts/gen_keyspace_doc.py", "--check"], cwd=ROOT, capture_output=True,
                       text=True)
    assert r.returncode == 0, r.stderr
