"""The fake's module state (``CALLS``, ``FAULTS``, ``OVERRIDE``, ``STATE``) and its reset: see the package's docstring."""

import json
import os
import sys


class _Calls(list):
    """The call record; also written to ``FAKE_FUN3D_LOG`` when that is set."""

    def append(self, item):
        super().append(item)
        path = os.environ.get("FAKE_FUN3D_LOG")
        if path:
            with open(path, "a") as fh:  # one write of one line: ranks may share the file
                fh.write(json.dumps([item[0], _plain(item[1]), world_rank()]) + "\n")


def world_rank():
    """This process's MPI world rank if MPI is up (FUN3D is an MPI program), else 0."""
    mpi = sys.modules.get("mpi4py.MPI")
    if mpi is not None and mpi.Is_initialized() and not mpi.Is_finalized():
        return mpi.COMM_WORLD.Get_rank()
    return 0


def _plain(v):
    if hasattr(v, "tolist"):
        return v.tolist()
    if isinstance(v, (tuple, list)):
        return [_plain(a) for a in v]
    if isinstance(v, dict):
        return {str(k): _plain(a) for k, a in v.items()}
    if v is None or isinstance(v, (bool, int, float, str)):
        return v
    return repr(v)


CALLS = _Calls()
FAULTS = {}
OVERRIDE = {}
STATE = {"PR": {}, "TR": {}, "n_iterate": 0, "n_start": 0}


def _env_faults():
    text = os.environ.get("FAKE_FUN3D_FAULTS")
    if text:
        FAULTS.update({str(k): int(v) for k, v in json.loads(text).items()})


def reset():
    CALLS.clear()
    FAULTS.clear()
    OVERRIDE.clear()
    STATE.update(PR={}, TR={}, n_iterate=0, n_start=0)
    _env_faults()


_env_faults()

