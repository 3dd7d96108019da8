"""Surrogate aerodynamic coefficient models (numpy + standard library; never imports jax).

Each model is a module written once against the array API: ``coefficients(fc, params, xp)``
with ``xp`` = ``numpy`` (socket server, FUN3D-side Python) or ``jax.numpy`` (inside ``jit``,
``vmap``, ``grad``). Every model module exposes ``Params`` (a NamedTuple, hence a JAX pytree),
``default_params()``, ``uncertainty()`` (1-sigma, same structure), ``MACH_RANGE``,
``REFERENCE`` (d_m, L_m, S_m2, x_cg_from_nose_m, x_cg_over_d) and ``coefficients``, which returns
``(C, out_of_range)`` with C = (C_A, C_Y, C_N, C_LL, C_M, C_LN) in POST2 body axes about the CG
(see :mod:`oracles.interface`). ``coefficients(fc, params, xp)`` is ``evaluate(fc,
prepare(params, xp), xp)``: ``prepare`` does the work that does not depend on the flight
condition (PCHIP slopes), so a host oracle does it once and JAX traces it with the rest.
Models, formulas and sources: ``docs/surrogates.md``.

* ``anf`` — Army-Navy Basic Finner, from published aeroballistic-range data.
* ``siad`` — SIAD range model: a synthetic, representative blunt body.
"""

from oracles.surrogates import anf, siad

SURROGATES = {"anf": anf, "siad": siad}

__all__ = ["SURROGATES", "anf", "siad"]
