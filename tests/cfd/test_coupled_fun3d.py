"""The coupled driver through the callback bridge on the FUN3D backend over the fake ``fun3d``.

What the solver is handed at every substep is checked against the frame chain
(``sixdof_jax.env.frames.cfd_pose``) evaluated here on the interpolated substep states: grid
units, grid → O (F → O), and the CG of the grid landing on the CG position in O. The jet
boundary values it gets are the driver's ramped ratios; the coefficients it returns are the
ANF surrogate's at the request's flight condition up to the fake's finite-difference motion.
"""

import math
import os
import sys

import numpy as np
import pytest

import sixdof_jax  # noqa: F401  (x64)
import jax
import jax.numpy as jnp

from tests.fun3d_helpers import FAKE, MOVING, _nml
from tests.helpers import flat_model

from oracles.fun3d import Fun3dBackend
from oracles.surrogates import anf
from sixdof_jax.aero import Callback
from sixdof_jax.cfd import jets as J
from sixdof_jax.cfd.coupled import Coupling, propagate_coupled
from sixdof_jax.env.frames import cfd_pose, grid_transform_nd, make_reference
from sixdof_jax.cfd.interpolate import substep_states
from sixdof_jax.env.kinematics import initial_state
from sixdof_jax.core.airdata import air_data

D, K, DT, N = 0.03, 3, 2e-4, 4


@pytest.fixture(scope="module")
def coupled(tmp_path_factory):
    path = tmp_path_factory.mktemp("anf_project")
    sys.path.insert(0, FAKE)
    for m in [m for m in sys.modules if m == "fun3d" or m.startswith("fun3d.")]:
        del sys.modules[m]
    import fun3d

    fun3d.reset()
    model = flat_model(None)
    x0 = initial_state(model.planet, lat=0.0, lon=0.0, alt=0.0, v_NED=[680.0, 0, 0],
                       euler=[0.2, math.radians(3.0), math.radians(-1.0)],
                       omega_B=[40.0, 6.0, -4.0])
    ad = air_data(model, x0, 0.0, model.rates)
    a_ref, rho = float(ad.fc.a), float(ad.fc.rho)
    mach = float(ad.fc.mach)
    ref = make_reference(model.planet, x0, 0.0, r_cg_F=[5.5 * D, 0.0, 0.0], L_grid=1.0,
                         L_ref=D, a_ref=a_ref)
    with open(os.path.join(path, "fun3d.nml"), "w") as fh:
        fh.write(_nml(DT / K * a_ref / D).replace("mach_number = 2.0", f"mach_number = {mach!r}"))
    with open(os.path.join(path, "moving_body.input"), "w") as fh:
        fh.write(MOVING)
    backend = Fun3dBackend(str(path), r_cg_grid=[5.5, 0.0, 0.0], S_grid=math.pi / 4,
                           L_grid=1.0, q_ref_Pa=0.5 * rho * (mach * a_ref) ** 2, jet_bc=(3, 4))
    jets = J.Jets.create(r_B=[[-0.12, 0.0, 0.0], [-0.12, 0.0, 0.0]],
                         d_B=[[0.0, 0.0, 1.0], [0.0, 1.0, 0.0]], A_t_m2=2e-5,
                         p0_ref_Pa=[2.0e6, 1.0e6], T0_ref_K=300.0, k_up_Pa_s=1.0e9,
                         k_down_Pa_s=1.0e9, bc=(3, 4))
    sched = J.Schedule(t_s=jnp.array([0.0]), levels=jnp.array([[1.0, 1.0]]))
    model = flat_model(Callback(oracle=backend, jacobian="none"))
    tr = propagate_coupled(model, x0, dt=DT, n_steps=N, coupling=Coupling(
        ref=ref, k=K, jets=jets, controller=sched))
    calls = list(fun3d.CALLS)
    yield dict(tr=tr, ref=ref, model=model, calls=calls)
    backend.close()
    fun3d.reset()
    sys.path.remove(FAKE)


def _take(xs, i):
    return jax.tree.map(lambda a: a[i], xs)


def test_transforms_are_the_frame_chain_pose_at_every_substep(coupled):
    tr, ref, planet = coupled["tr"], coupled["ref"], coupled["model"].planet
    sent = [c[1][0] for c in coupled["calls"] if c[0] == "input_rigid_transform"]
    assert len(sent) == N * K
    worst = 0.0
    for n in range(N):
        if n == 0:  # the start: the flow solver steps at X(t0)
            subs = [(_take(tr.x, 0), 0.0)] * K
        else:
            xs = substep_states(_take(tr.x, n - 1), _take(tr.x, n), DT, K)
            subs = [(_take(xs, j), (n - 1) * DT + (j + 1) * DT / K) for j in range(K)]
        for j, (x, t) in enumerate(subs):
            pose = cfd_pose(planet, x, t, ref)
            T = sent[n * K + j]
            np.testing.assert_allclose(T, grid_transform_nd(pose), rtol=0, atol=1e-11)
            # F -> O rotation, and the grid's CG (5.5 calibres aft of the nose) on r_O
            np.testing.assert_allclose(T[:3, :3], pose.R_OF, rtol=0, atol=1e-14)
            cg = T @ np.array([5.5, 0.0, 0.0, 1.0])
            np.testing.assert_allclose(cg[:3], pose.r_O_nd, rtol=0, atol=1e-11)
            worst = max(worst, float(np.abs(T - grid_transform_nd(pose)).max()))
    print(f"\nmax |T_sent - T_frame_chain| over {N * K} substeps: {worst:.1e} grid units")
    assert float(np.abs(np.asarray(tr.x.omega_B[-1] - tr.x.omega_B[0])).max()) > 1e-3  # it moved


def test_jet_boundary_values_are_the_ramped_ratios(coupled):
    tr, calls = coupled["tr"], coupled["calls"]
    PR = [c[1] for c in calls if c[0] == "bc_input_total_pressure_ratio"]
    TR = [c[1] for c in calls if c[0] == "bc_input_total_temperature_ratio"]
    got_PR = np.array([v for _, v in PR]).reshape(N, K, 2)
    got_TR = np.array([v for _, v in TR]).reshape(N, K, 2)
    assert [b for b, _ in PR[:2]] == [3, 4]
    np.testing.assert_array_equal(got_PR, np.asarray(tr.PR))
    np.testing.assert_array_equal(got_TR, np.asarray(tr.TR))
    assert got_PR[-1, -1, 0] > got_PR[1, 0, 0] > 1.0  # ramping up


def test_coefficients_are_the_surrogates_at_the_request(coupled):
    tr, model = coupled["tr"], coupled["model"]
    for n in range(1, N):
        fc = air_data(model, _take(tr.x, n), tr.t[n], model.rates).fc
        C_s = np.asarray(anf.coefficients(fc, anf.default_params(), xp=np)[0], float)
        C_b = np.asarray(tr.C[n])
        print(f"step {n}: backend {np.round(C_b, 5)}  surrogate {np.round(C_s, 5)}")
        # the fake differences the grid motion over one substep: α, β and rates to O(Δt_fs)
        np.testing.assert_allclose(C_b, C_s, rtol=0, atol=2e-3 * np.abs(C_s).max())
