"""The server's checks of what a client sends: a step's request, a checkpoint tag, a run key.

Every field the server uses is checked here, to the letter of docs/wire.md; a bad one raises
:class:`~oracles.wire.protocol.ProtocolError` code ``field`` naming it (never an exception of
another kind, which would drop the connection without an answer).
"""

from __future__ import annotations

import re

import numpy as np

from ...interface import FLIGHT_CONDITION_FIELDS, FlightCondition, OracleRequest
from .. import protocol as P

__all__ = ["MAX_POSE_KEYS", "MAX_POSE_SIZE", "MAX_STEP", "TAG_RULE", "step_request", "tag",
           "run_key", "first_step"]

# a coupled step sends ~20 pose arrays; the largest is sub_T_nd (k, 4, 4): 1024 numbers fit
# k <= 64 substeps per step and keep a step frame under ~0.5 MiB
MAX_POSE_KEYS, MAX_POSE_SIZE = 32, 1024
MAX_STEP = 2 ** 53  #: |step| below this: every index a double (a JSON reader) holds exactly
# fullmatch: "$" would also match before a final newline ("abc\n")
_TAG = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]{0,63}")
TAG_RULE = "1-64 characters of [A-Za-z0-9_.-] not starting with '.' or '-'"


def _numeric_array(v, what: str) -> np.ndarray:
    """A rectangular nested list of finite JSON numbers as an array (strings, bools, ``null``,
    ragged lists and numbers no double holds are refused)."""
    bad = P.ProtocolError("field", f"{what} must hold at most {MAX_POSE_SIZE} finite numbers "
                                   "(a rectangular array of JSON numbers)")
    level, shape, n = [v], [], 0
    while any(isinstance(x, list) for x in level):  # breadth first: no recursion to exhaust
        if not all(isinstance(x, list) for x in level) or len({len(x) for x in level}) != 1:
            raise bad
        shape.append(len(level[0]))
        level = [y for x in level for y in x]
        n = len(level)
        if n > MAX_POSE_SIZE:
            raise bad
    if not all(P.is_number(x) for x in level):
        raise bad
    return np.asarray(level, dtype=float).reshape(shape) if shape else np.asarray(v, float)


def _pose(pose):
    if pose is None:
        return None
    if not isinstance(pose, dict) or len(pose) > MAX_POSE_KEYS:
        raise P.ProtocolError("field", f"step.pose must be an object of at most {MAX_POSE_KEYS} "
                                       "arrays")
    return {key: _numeric_array(v, f"step.pose.{key[:40]}") for key, v in pose.items()}


def step_request(msg: dict) -> OracleRequest:
    """The :class:`~oracles.interface.OracleRequest` of a ``step`` message."""
    k = P.check(msg, "step", int)
    if not -MAX_STEP < k < MAX_STEP:
        raise P.ProtocolError("field", f"step.step must be an integer of magnitude below 2**53, "
                                       f"got {str(k)[:40]}...")
    t, dt = P.check(msg, "t", float), P.check(msg, "dt", float)
    fc = FlightCondition(*P.floats(msg.get("fc"), len(FLIGHT_CONDITION_FIELDS), "step.fc"))
    return OracleRequest(t=t, step=k, dt=dt, fc=fc, pose=_pose(msg.get("pose")))


def tag(msg: dict) -> str:
    """A checkpoint's ``tag`` (never a path)."""
    value = P.check(msg, "tag", str)
    if not _TAG.fullmatch(value):
        raise P.ProtocolError("field", f"a checkpoint tag is {TAG_RULE}; got {value[:70]!r}")
    return value


def run_key(msg: dict):
    """``hello``'s optional ``run``: the key that checkpoints are kept under (same rule as a
    tag), or ``None``."""
    if msg.get("run") is None:  # absent, or null
        return None
    value = P.check(msg, "run", str)
    if not _TAG.fullmatch(value):
        raise P.ProtocolError("field", f"hello.run (a run key) is {TAG_RULE}; got "
                                       f"{value[:70]!r}")
    return value


def first_step(msg: dict) -> int:
    """``init``'s ``first_step`` (default 0)."""
    k = P.check(msg, "first_step", int, optional=True) or 0
    if not -MAX_STEP < k < MAX_STEP:
        raise P.ProtocolError("field", "init.first_step must be an integer of magnitude below "
                                       "2**53")
    return k
