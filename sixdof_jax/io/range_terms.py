"""``[aero] model = "aeroballistic"``: the case-file keys of the range-reduction terms.

Each term is off unless its key is given (``sixdof_jax/aero/aeroballistic.py``, module
docstring): ``C_m0 C_n0`` (trim), ``C_l_delta`` with the fin cant ``delta_f_deg`` |
``delta_f_rad`` (fin-cant roll driving; both or neither), ``C_Ypa`` (Magnus force), ``C_Nq``
(normal force of the pitch rate), ``C_Na3`` (cubic normal force). The schema:
``docs/cases.md``.
"""

from __future__ import annotations

from sixdof_jax.io.reader import DEG, Table, f64

__all__ = ["RANGE_CASE_KEYS", "range_terms"]

_COEFFS = ("C_m0", "C_n0", "C_l_delta", "C_Ypa", "C_Nq", "C_Na3")
_CANT = {"delta_f_deg": DEG, "delta_f_rad": 1.0}
#: the keys the aeroballistic builder accepts for the range-reduction terms
RANGE_CASE_KEYS = [*_COEFFS, *_CANT]


def range_terms(t: Table) -> dict:
    """The ``Aeroballistic`` fields of the range-reduction terms given in ``[aero]`` (absent
    keys are left out: the model's ``None``, a term not formed)."""
    kw = {k: f64(t.number(k)) for k in _COEFFS if t.has(k)}
    key, cant = t.alternatives(_CANT, what="fin cant angle")
    if ("C_l_delta" in kw) != (key is not None):
        given, missing = (("C_l_delta", "delta_f_deg | delta_f_rad") if key is None
                          else (key, "C_l_delta"))
        raise t.error(missing, f"missing: fin-cant roll driving is C_l_delta [1/rad] times "
                               f"the cant angle; {given} is given, give both or neither")
    if key is not None:
        kw["delta_f"] = f64(cant)
    return kw
