"""The case-file tables of the coupled driver, [coupling] and [startup] (docs/cases.md).

The shipped anf_rcs_pulse case's values arrive where the schema says, and each bad value is a
CaseError naming ``[table] key`` and what is accepted (parsing only). A short run of the case
through ``sixdof run``: tests/cli/test_run_coupled.py.
"""

import copy
import math
import re
import tomllib

import numpy as np
import pytest

import sixdof_jax  # noqa: F401  (x64)
from sixdof_jax.aero.jet_interaction import JetInteraction
from sixdof_jax.cfd.jets import Schedule
from sixdof_jax.io import CaseError, load_case, parse_case
from sixdof_jax.io.case import case_path

SRC = "t.toml"


@pytest.fixture(scope="module")
def data():
    with open(case_path("anf_rcs_pulse"), "rb") as fh:
        return tomllib.load(fh)


def _parse(data, edit):
    d = copy.deepcopy(data)
    edit(d)
    return parse_case(d, source=SRC)


def test_shipped_case_fields(data):
    case = load_case("anf_rcs_pulse")
    cp, su = case.coupling, case.startup
    assert case.is_coupled and cp.k == 4 and cp.order == "cubic" and cp.freeze == "coefficients"
    assert cp.jets.n == 1 and isinstance(cp.controller, Schedule)
    jt = data["coupling"]["jets"][0]
    np.testing.assert_array_equal(np.asarray(cp.jets.r_B), [jt["r_B_m"]])
    assert float(cp.jets.A_t_m2[0]) == jt["A_t_m2"]
    assert float(cp.jets.k_down_Pa_s[0]) == jt["k_down_Pa_s"]
    np.testing.assert_array_equal(np.asarray(cp.controller.levels), [[1.0], [0.0]])
    assert isinstance(case.model.aero, JetInteraction)
    assert float(case.model.aero.K_M) == data["coupling"]["K_M"]
    assert su.n_hist == 8 and su.tau_s == 0.002 and su.C0 == "surrogate" and su.n_sub == 4
    # T_hist_s: the same history in seconds; [startup] alone: no [coupling] object
    c2 = _parse(data, lambda d: (d.pop("coupling"), d["startup"].pop("n_hist"),
                                 d["startup"].update(T_hist_s=8 * d["integration"]["dt_s"])))
    assert c2.startup.n_hist == 8 and c2.coupling is None and c2.is_coupled
    assert not isinstance(c2.model.aero, JetInteraction)
    # the frame reference from its keys
    c3 = _parse(data, lambda d: d["coupling"].update(L_grid=2.0, r_cg_F_m=[0.165, 0, 0]))
    assert float(c3.coupling.ref.L_grid) == 2.0
    np.testing.assert_array_equal(np.asarray(c3.coupling.ref.r_cg_F), [0.165, 0, 0])


def _set(table, **kv):
    def edit(d):
        t = d
        for part in table.split("."):
            t = t[part] if not part.isdigit() else t[int(part)]
        for k, v in kv.items():
            if v is None:
                t.pop(k, None)
            else:
                t[k] = v
    return edit


BAD = [
    (_set("coupling", k=0), r"\[coupling\] k: must be a positive integer"),
    (_set("coupling", k=2.5), r"\[coupling\] k: must be an integer, got a number 2.5"),
    (_set("coupling", order="quintc"),
     r"\[coupling\] order: 'quintc' is not one of 'cubic', 'quintic' \(did you mean 'quintic'"),
    (_set("coupling", freeze="load"), r"\[coupling\] freeze: 'load' is not one of .*'loads'"),
    (_set("coupling", orderr="cubic"),
     r"\[coupling\] orderr: unknown key \(did you mean 'order'\?\); accepted: k, order"),
    (_set("coupling", schedule=None), r"\[coupling\] schedule: missing required table"),
    (_set("coupling.jets.0", A_t_m2=-1.0), r"\[coupling\.jets\.0\] A_t_m2: must be > 0"),
    (_set("coupling.jets.0", d_B=[0.0, 0.0, 0.0]),
     r"\[coupling\.jets\.0\] d_B: the exhaust direction must not be zero"),
    (_set("coupling.jets.0", r_B_m=[1.0, 2.0]), r"\[coupling\.jets\.0\] r_B_m: must be an array of 3"),
    (_set("coupling.jets.0", p0_ref=2e6),
     r"\[coupling\.jets\.0\] p0_ref: unknown key \(did you mean 'p0_ref_Pa'\?\)"),
    (_set("coupling", jets=[]), r"\[coupling\] jets: must be a non-empty array of tables"),
    (_set("coupling.schedule", t_s=[0.012, 0.002]),
     r"\[coupling\.schedule\] t_s: must be a non-empty, strictly increasing"),
    (_set("coupling.schedule", levels=[[1.0, 0.0]]),
     r"\[coupling\.schedule\] levels: must be a 2x1 array or an array of 2"),
    (_set("coupling.schedule", levels=[-1.0, 0.0]), r"\[coupling\.schedule\] levels: must be >= 0"),
    (_set("coupling", p0_init_Pa=[1e5, 1e5]), r"\[coupling\] p0_init_Pa: must be an array of 1"),
    (lambda d: (d["coupling"].pop("jets"), d["coupling"].pop("schedule")),
     r"\[coupling\] K_F: needs jets"),
    (_set("startup", T_hist_s=0.001), r"\[startup\] n_hist \| T_hist_s: give exactly one"),
    (_set("startup", n_hist=None, T_hist_s=0.001),
     r"\[startup\] T_hist_s: = 0.001 s is not a whole number \(>= 1\) of steps"),
    (_set("startup", n_hist=0), r"\[startup\] n_hist: must be a positive integer"),
    (_set("startup", tau_s=-1.0), r"\[startup\] tau_s: must be > 0"),
    (_set("startup", C0="surogate"),
     r"\[startup\] C0: 'surogate' is not one of 'zero', 'surrogate' \(did you mean 'surrogate'"),
    (_set("startup", C0=[0.1, 0.2]), r"\[startup\] C0: must be an array of 6"),
    (_set("startup", C0=3), r"\[startup\] C0: must be one of 'zero', 'surrogate' or 6 numbers"),
    (_set("integration", stop_alt_m=None),
     (r"\[integration\] stop_alt_m: the coupled driver \(\[coupling\] and \[startup\]\) has "
      r"no ground stop; set stop_alt_m = \"none\"")),
    (_set("integration", scheme="standard"), r"\[integration\] scheme: .* use \"frozen\""),
    (_set("integration", n_steps=None, t_final_s=0.01),
     r"\[integration\] t_final_s: the coupled driver .* give n_steps"),
    (_set("integration", save_every=2, n_steps=60), r"\[integration\] save_every: .* use 1"),
    (_set("integration", attitude="euler"), r"\[integration\] attitude: .* needs \"quaternion\""),
]


@pytest.mark.parametrize("edit, match", BAD, ids=[re.sub(r"\W+", "_", m[:40]) for _, m in BAD])
def test_bad_values_name_the_key(data, edit, match):
    with pytest.raises(CaseError, match=match) as e:
        _parse(data, edit)
    assert str(e.value).startswith(f"{SRC}: [")


def test_coupling_table_must_be_a_table(data):
    with pytest.raises(CaseError, match=r"\[coupling\] must be a table, got"):
        _parse(data, lambda d: d.update(coupling=3))
    assert math.isfinite(load_case("anf_rcs_pulse").dt)

