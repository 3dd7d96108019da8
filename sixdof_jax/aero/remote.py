"""An oracle object that asks an oracle server over a socket (docs/wire.md), used through
:class:`sixdof_jax.aero.callback.Callback`::

    oracle = RemoteOracle("tcp://127.0.0.1:5005")
    model = model.replace("aero", sj.Callback(oracle))

Its ``stateless`` flag is the server's: a stateful backend (CFD) answers each step once and the
propagator must use the frozen scheme. ``step_offset`` is added to every step index: the coupled
driver (:mod:`sixdof_jax.cfd.runlog`) runs ``propagate`` in chunks whose steps count from 0.
"""

from __future__ import annotations

import math
from collections import OrderedDict

import numpy as np

from oracles.interface import OracleReply, OracleRequest
from oracles.wire.client import ServerGone, WireClient, WireError

__all__ = ["RemoteOracle", "ServerGone", "WireError"]


class RemoteOracle:
    """The :class:`~oracles.interface.Oracle` interface over a :class:`WireClient`.

    Arguments:
        address: ``tcp://HOST:PORT``.
        token: the server's token (or ``token_file``, a file holding it).
        timeout: seconds to wait for each step's answer.
        config: the ``init`` configuration sent to the backend.
        first_step: the step index the session starts at.
        prefetch_jacobian: ask a stateful backend for its Jacobian with every step (so that it
            is computed while the backend is at that step and cached by the server). Needed to
            differentiate through ``jax.checkpoint``: the rematerialized backward pass asks for
            step k's Jacobian after the backend has moved on.
        run_key: the run the server keeps this oracle's checkpoints under (sent in ``hello``;
            ``None``: the session's own, so no other session can restore them). Kept across
            :meth:`connect`; :meth:`bind_run` sets it later (the coupled driver binds its run's
            fingerprint, docs/wire.md "checkpoint and restore").
        binary: steps without a pose as binary frames where the server offers them (default;
            the same doubles as JSON, docs/wire.md "Binary step frames"); ``False``: JSON only.

    Attributes:
        stateless: as the server reports for its backend.
        step_offset: added to the step index of every request.
        diagnostics: ``{step: dict}`` of the last answered steps' diagnostics.
        failure: ``None``, or the message of the connection failure that ended this oracle
            (every later request fails at once with it, instead of waiting again).

    Raises:
        ServerGone, WireError: as :class:`~oracles.wire.client.WireClient`.
    """

    def __init__(self, address, *, token=None, token_file=None, timeout=60.0,
                 connect_timeout=10.0, config=None, first_step=0, keep_diagnostics=1 << 16,
                 prefetch_jacobian=False, run_key=None, binary=True):
        if token is None and token_file is not None:
            with open(token_file) as fh:
                token = fh.read().strip()
        self._token, self._timeout, self._connect_timeout = token, timeout, connect_timeout
        self.jacobian_wrt = ("fc",)
        self.prefetch_jacobian = bool(prefetch_jacobian)
        self.step_offset = 0
        self.diagnostics: OrderedDict[int, dict] = OrderedDict()
        self._keep = keep_diagnostics
        self.run_key = run_key
        self.binary = bool(binary)
        self.client = None
        self.connect(address, config=config, first_step=first_step)

    def connect(self, address, *, config=None, first_step=0) -> None:
        """(Re)connect to a server (a restarted one, on resume) and open a session. The object
        stays the same, so a jitted propagation around it is not compiled again.

        Raises:
            ServerGone, WireError: as at construction; ValueError: the new server's backend is
            stateful where the old one was stateless or the other way round.
        """
        if self.client is not None:
            self.client.close()
        self.failure = None
        self._session = (config, first_step)
        self.client = WireClient(address, token=self._token, timeout=self._timeout,
                                 connect_timeout=self._connect_timeout, run=self.run_key,
                                 binary=self.binary)
        stateless = bool(self.client.hello.get("stateless", False))
        if hasattr(self, "stateless") and stateless != self.stateless:
            self.client.close()
            kind = "stateless" if stateless else "stateful"
            raise ValueError(f"{address}: its backend is {kind}, unlike the server this oracle "
                             f"was made for")
        self.url = self.client.url
        self.stateless = stateless
        self._has_jacobian = bool(self.client.hello.get("jacobian", False)) and not stateless
        self.client.init(config, first_step)

    def bind_run(self, run_key: str) -> None:
        """Keep this oracle's checkpoints under ``run_key`` from now on: a new session on the
        same server with that key in its ``hello`` (nothing is reconnected when it already has
        it). Call it before the run's first step or restore."""
        if run_key == self.run_key and self.client is not None:
            return
        self.run_key = run_key
        config, first_step = self._session
        self.connect(self.url, config=config, first_step=first_step)

    def _step(self, request: OracleRequest, jacobian=False) -> dict:
        k = int(request.step) + self.step_offset
        if self.failure is not None:
            raise ServerGone(f"step {k} not asked: {self.failure}")
        try:
            return self.client.step(request, k, jacobian=jacobian)
        except ServerGone as e:
            self.failure = str(e)
            raise

    def evaluate(self, request: OracleRequest) -> OracleReply:
        """Ask the server for step ``request.step + step_offset``.

        Raises:
            ServerGone: the server died, hung past the timeout or sent garbage; WireError: it
            refused the step; ValueError: it answered non-finite coefficients.
        """
        reply = self._step(request, jacobian=self.prefetch_jacobian and self._has_jacobian)
        k = int(request.step) + self.step_offset
        C = np.asarray(reply["C"], dtype=float)
        status = reply.get("status", 0)
        if not isinstance(status, int) or isinstance(status, bool) or status not in (0, 1, 2):
            raise ValueError(f"the oracle server sent status {status!r} for step {k}; a status "
                             "is 0 (ok), 1 (out of range) or 2 (failed)")
        if status != 2 and not np.all(np.isfinite(C)):
            raise ValueError(f"the oracle server answered non-finite coefficients for step {k}: "
                             f"{[c if math.isfinite(c) else 'nan' for c in C.tolist()]}")
        diag = reply.get("diagnostics") if isinstance(reply.get("diagnostics"), dict) else {}
        self.diagnostics[k] = diag
        while len(self.diagnostics) > self._keep:
            self.diagnostics.popitem(last=False)
        return OracleReply(C=C, status=status, diagnostics=diag)

    @property
    def jacobian(self):
        """``jacobian(request)`` from the server for a stateful backend that has one (the bridge
        differentiates a stateless backend by finite differences of ``evaluate``), else None."""
        if not self._has_jacobian:
            return None
        return lambda request: self._step(request, jacobian=True)["J"]

    @property
    def can_checkpoint(self) -> bool:
        """Whether the server can checkpoint this backend (its handshake says so)."""
        return bool(self.client.hello.get("checkpoint", False))

    def checkpoint(self, tag: str) -> dict:
        """Ask the server to checkpoint the backend (after the last answered step) as ``tag``."""
        return self.client.checkpoint(tag)

    def restore(self, tag: str) -> dict:
        """Ask the server to restore the backend from checkpoint ``tag``."""
        return self.client.restore(tag)

    def close(self) -> None:
        """End the session."""
        self.client.close()

    def __repr__(self) -> str:
        return f"RemoteOracle({self.url!r})"
