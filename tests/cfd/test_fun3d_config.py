"""fun3d_config: the served FUN3D backend's reference quantities, checked by hand."""

import math

import pytest

import sixdof_jax  # noqa: F401  (x64)
from sixdof_jax.cfd import jets as J
from sixdof_jax.env.frames import make_reference
from sixdof_jax.cfd.fun3d_config import fun3d_config
from sixdof_jax.env.kinematics import initial_state
from sixdof_jax.env.planet import Planet


def test_grid_units_and_dynamic_pressure_by_hand():
    planet = Planet.flat()
    x0 = initial_state(planet, lat=0.0, lon=0.0, alt=0.0, v_NED=[680.0, 0, 0],
                       euler=[0.0, 0.0, 0.0], omega_B=[0.0, 0.0, 0.0])
    D = 0.03  # one calibre; the grid in units of half a calibre: L_grid = 2 per L_ref = D
    ref = make_reference(planet, x0, 0.0, r_cg_F=[5.5 * D, 0.01, -0.02], L_grid=2.0, L_ref=D,
                         a_ref=340.0)
    jets = J.Jets.create(r_B=[[-0.1, 0, 0], [-0.1, 0, 0]], d_B=[[0, 0, 1.0], [0, 1.0, 0]],
                         A_t_m2=1e-5, p0_ref_Pa=1e6, T0_ref_K=300.0, k_up_Pa_s=1e9,
                         k_down_Pa_s=1e9, bc=(7, 9))
    c = fun3d_config(ref, S_m2=math.pi * D * D / 4, rho_ref=1.2, mach_ref=2.0, jets=jets)
    # 1 m = 2/D grid units: CG (11, 0.01 * 2/D, -0.02 * 2/D), area (pi/4) D^2 (2/D)^2 = pi
    assert c["r_cg_grid"] == pytest.approx([11.0, 0.02 / D, -0.04 / D], rel=1e-15)
    assert c["S_grid"] == pytest.approx(math.pi, rel=1e-15)
    assert c["L_grid"] == 2.0
    assert c["q_ref_Pa"] == pytest.approx(0.5 * 1.2 * (2.0 * 340.0) ** 2, rel=1e-15)
    assert (c["jet_bc"], c["body"], c["mach_ref"]) == ([7, 9], 1, 2.0)
    assert fun3d_config(ref, S_m2=1.0, rho_ref=1.0, mach_ref=1.0)["jet_bc"] == []
    with pytest.raises(ValueError, match="rho_ref must be finite and > 0, got -1"):
        fun3d_config(ref, S_m2=1.0, rho_ref=-1, mach_ref=2.0)
