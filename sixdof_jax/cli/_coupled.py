"""``sixdof run CASE --oracle tcp://HOST:PORT [--resume DIR]``: the coupled-run part of ``run``.

A case with ``[coupling]``/``[startup]`` runs the coupled driver (substeps, jets, the startup
history) against the server; other cases the plain propagator (sixdof_jax/cfd/runlog.py).
A resume of another run (its fingerprint in ``run.json``), a replay that does not reproduce
the log, or a damaged log is a one-line error and exit status 1, with the log left as it was.
"""

from __future__ import annotations

import dataclasses

from sixdof_jax.cli._common import err as _err


def run_remote(case, args):
    """Run ``case`` with its aero on the server ``args.oracle`` through the coupled driver
    (log and checkpoints in ``args.resume`` or ``OUT/coupled``); returns the
    :class:`~sixdof_jax.cfd.runlog.CoupledResult`, or an exit status on failure."""
    from oracles.wire.client import ServerGone, WireError
    from sixdof_jax.aero.callback import Callback
    from sixdof_jax.aero.remote import RemoteOracle
    from sixdof_jax.cfd.runlog import run_coupled

    if not args.oracle:
        _err("--resume needs --oracle tcp://HOST:PORT (the restarted server)")
        return 2
    try:
        oracle = RemoteOracle(args.oracle, token_file=args.token_file,
                              timeout=args.oracle_timeout)
    except (ServerGone, WireError, ValueError, OSError) as e:
        _err(str(e))
        return 1
    model = dataclasses.replace(case.model, aero=Callback(oracle))
    run_dir = args.resume or (args.out / "coupled")
    kw = {}
    if case.is_coupled:  # [coupling]/[startup]: the coupled driver, the history from the case
        from sixdof_jax.io.coupling import case_coupling, case_history

        kw = dict(coupling=case_coupling(case), history=case_history(case), scheme="frozen",
                  t_final=None, stop_alt_m=None)
    else:
        kw = dict(scheme=case.scheme, t_final=case.t_final, stop_alt_m=case.stop_alt_m)
    try:
        res = run_coupled(model, case.x0, run_dir, dt=case.dt, n_steps=case.n_steps,
                          chunk_steps=args.chunk_steps, checkpoint_every=args.checkpoint_every,
                          t0=case.t0, resume=args.resume is not None, **kw)
    except (ValueError, ServerGone, WireError) as e:  # a refused resume names what differs
        _err(str(e))
        return 1
    except OSError as e:
        _err(f"cannot write the coupled log in {str(run_dir)!r}: {e}")
        return 1
    finally:
        oracle.close()
    if res.resumed_from is not None:
        print(f"  resumed from the checkpoint at step {res.resumed_from}; replayed "
              f"{res.n_replayed} logged steps, max state difference {res.replay_max_diff}")
    print(f"  coupled log: {run_dir}")
    return res
