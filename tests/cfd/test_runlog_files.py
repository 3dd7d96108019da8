"""The pieces under a durable run's files: the fingerprint (sixdof_jax/_fingerprint.py) and the
JSON-lines reader and atomic writes (sixdof_jax/_durable.py).

Expected hashes are SHA-256 of canonical texts written out here by hand (hashlib, not the
module's encoder), so the encoding itself is pinned: it is the same on any machine.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io

import jax.numpy as jnp
import numpy as np
import pytest

from sixdof_jax._durable import LogCorrupt, atomic_write, read_jsonl
from sixdof_jax._fingerprint import canonical, differing, digest, fingerprint
from sixdof_jax._pytree import pytree_dataclass, static


def _sha(text):
    return hashlib.sha256(text.encode()).hexdigest()


@pytree_dataclass
class Drag:
    C_D: object
    kind: str = static("flat")
    oracle: object = static(None)


class Remote:
    """Stands for an oracle object: mutable, holding an address."""

    def __init__(self, url):
        self.url, self.calls = url, 0


def test_the_encoding_is_exact_and_pinned():
    assert digest(1.5) == _sha('["f","0x1.8000000000000p+0"]')
    assert digest(np.array([0.1, 2.0])) == _sha(
        '["a","float64",[2],["0x1.999999999999ap-4","0x1.0000000000000p+1"]]')
    # a jax array is hashed by its stored values: the same as numpy's
    assert digest(jnp.asarray([0.1, 2.0])) == digest(np.array([0.1, 2.0]))
    assert digest(np.float32(0.1)) != digest(np.float64(0.1))  # the dtype counts
    assert digest(np.zeros((2, 3))) != digest(np.zeros((3, 2)))  # so does the shape
    assert digest(float(np.nextafter(0.1, 1.0))) != digest(0.1)  # one ulp is another hash


def test_leaves_and_static_structure_count_an_oracle_by_its_type_only():
    a = Drag(C_D=jnp.asarray(0.3), oracle=Remote("tcp://10.0.0.1:5005"))
    b = Drag(C_D=jnp.asarray(0.3), oracle=Remote("tcp://127.0.0.1:6000"))
    b.oracle.calls = 7  # its state is no setting either
    assert digest(a) == digest(b)
    assert digest(dataclasses.replace(a, C_D=jnp.asarray(0.30000000000000004))) != digest(a)
    assert digest(dataclasses.replace(a, kind="conical")) != digest(a)
    assert canonical(a)[1].endswith("test_runlog_files.Drag")


def test_fingerprint_names_the_part_that_differs():
    now = fingerprint({"model": Drag(C_D=0.3), "x0": np.ones(3)})
    assert differing(now, now) == []
    other = fingerprint({"model": Drag(C_D=0.6), "x0": np.ones(3)})
    assert differing(other, now) == ["model"]
    assert differing(None, now) == ["fingerprint"]
    assert len(now["sha256"]) == 64 and now["sha256"] != other["sha256"]


def _log(tmp_path, body: bytes):
    p = tmp_path / "steps.jsonl"
    p.write_bytes(body)
    return p


GOOD = b'{"step":0}\n{"step":1}\n{"step":2}\n'


@pytest.mark.parametrize("tail", [b'{"step":3,"t"', b"\0\0\0\0\0\0", b'{"ste'])
def test_a_torn_last_line_is_dropped_with_a_message_and_cut_on_repair(tmp_path, tail):
    p = _log(tmp_path, GOOD + tail)
    msg = io.StringIO()
    assert [r["step"] for r in read_jsonl(p, repair=True, warn=msg)] == [0, 1, 2]
    assert f"dropped a torn last line ({len(tail)} bytes after line 3" in msg.getvalue()
    assert p.read_bytes() == GOOD


def test_a_whole_last_row_without_its_newline_is_kept_and_completed(tmp_path):
    p = _log(tmp_path, GOOD + b'{"step":3}')
    msg = io.StringIO()
    assert [r["step"] for r in read_jsonl(p, repair=True, warn=msg)] == [0, 1, 2, 3]
    assert msg.getvalue() == "" and p.read_bytes() == GOOD + b'{"step":3}\n'


@pytest.mark.parametrize("bad, what", [(b'{"step":1', "not a JSON object"),
                                       (b'{"t":1}', "a row without step"),
                                       (b"[1, 2]", "not a JSON object")])
def test_a_bad_middle_line_is_an_error_naming_the_line_and_nothing_is_cut(tmp_path, bad, what):
    body = b'{"step":0}\n' + bad + b'\n{"step":2}\n{"step":3}\n'
    p = _log(tmp_path, body)
    with pytest.raises(LogCorrupt, match=rf"steps.jsonl' line 2 of 4 is {what}: the file is "
                                         r"damaged before its end"):
        read_jsonl(p, repair=True, require=("step",))
    assert p.read_bytes() == body


def test_atomic_write_replaces_the_whole_file(tmp_path):
    p = tmp_path / "run.json"
    atomic_write(p, "old")
    atomic_write(p, b"new content")
    assert p.read_bytes() == b"new content"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["run.json"]
