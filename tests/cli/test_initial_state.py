"""The command line's initial state without a program: ``initial_state_numpy`` (numpy) equals
``initial_state`` (the JAX program) to round-off, on every branch of the arithmetic (round,
flat and spherical planets, an epoch offset, relative rates, the Euler-angle state, gimbal
lock, each of Shepperd's four quaternion formulas), and refuses what the JAX one refuses."""

from __future__ import annotations

import jax
import numpy as np
import pytest

from sixdof_jax.cli import _kept
from sixdof_jax.core.rotations import dcm_to_quat, euler321_to_dcm
from sixdof_jax.env.kinematics import initial_state, initial_state_numpy
from sixdof_jax.env.planet import Planet

EPS = np.finfo(float).eps
BASE = dict(lat=0.3, lon=-1.1, alt=9000.0, v_NED=[100.0, -20.0, 5.0], euler=[0.1, 0.2, 0.3],
            omega_B=[0.01, 0.02, 0.03])
CASES = {
    "wgs84": (Planet.wgs84(), {}),
    "wgs84, relative rates, t0": (Planet.wgs84(), dict(rates="relative", t0=1234.5)),
    "wgs84, Euler-angle state": (Planet.wgs84(), dict(attitude="euler")),
    "wgs84, south-west, high": (Planet.wgs84(), dict(lat=-1.2, lon=3.0, alt=4.0e5)),
    "sphere, rotating": (Planet.sphere(omega_rad_s=7.29e-5), dict(rates="relative")),
    "pseudo-flat": (Planet.pseudo_flat(), {}),
    "flat": (Planet.flat(), dict(north=120.0, east=-45.0)),
    "flat, Euler-angle state": (Planet.flat(), dict(attitude="euler", north=3.0)),
    "gimbal lock": (Planet.wgs84(), dict(attitude="euler", euler=[0.4, np.pi / 2, -0.7])),
    "at a pole": (Planet.wgs84(), dict(lat=np.pi / 2, lon=0.0)),
}


def _agree(a, b):
    """Equal to round-off: a few ulps of each leaf's largest magnitude."""
    for u, v in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        u, v = np.asarray(u), np.asarray(v)
        assert u.shape == v.shape and u.dtype == v.dtype == np.float64
        scale = max(1.0, float(np.max(np.abs(v))))
        assert np.max(np.abs(u - v)) <= 16 * EPS * scale, (u, v)


@pytest.mark.parametrize("name", list(CASES))
def test_numpy_initial_state_equals_the_programs(name):
    planet, kw = CASES[name]
    args = {**BASE, **kw}
    want = initial_state(planet, **args)
    got = initial_state_numpy(planet, **args)
    assert all(isinstance(x, np.ndarray) for x in jax.tree.leaves(got))
    _agree(got, want)
    _agree(_kept.initial_state(planet, **args), want)  # what the command line loads


def test_each_of_shepperds_formulas():
    # on a flat planet R_IB is the attitude itself: these angles make each of the four
    # diagonal terms of Shepperd's method (w, x, y, z) the largest in turn
    branches = set()
    for euler in ([0.1, 0.2, 0.3], [np.pi - 0.1, 0.05, 0.02], [0.05, np.pi - 0.1, 0.02],
                  [0.02, 0.05, np.pi - 0.1], [np.pi, 0.0, 0.0], [0.0, 0.0, np.pi]):
        R = np.asarray(euler321_to_dcm(*euler))
        branches.add(int(np.argmax([1 + np.trace(R), 1 + R[0, 0] - R[1, 1] - R[2, 2],
                                    1 - R[0, 0] + R[1, 1] - R[2, 2],
                                    1 - R[0, 0] - R[1, 1] + R[2, 2]])))
        args = {**BASE, "euler": euler}
        got = initial_state_numpy(Planet.flat(), **args)
        _agree(got, initial_state(Planet.flat(), **args))
        # the quaternion of the matrix, scalar part >= 0
        np.testing.assert_allclose(got.att, np.asarray(dcm_to_quat(R)), atol=4 * EPS)
        assert got.att[0] >= 0.0
    assert branches == {0, 1, 2, 3}


def test_numpy_initial_state_refuses_what_the_program_refuses():
    for bad in (dict(rates="body"), dict(attitude="matrix")):
        with pytest.raises(ValueError) as want:
            initial_state(Planet.wgs84(), **{**BASE, **bad})
        with pytest.raises(ValueError) as got:
            initial_state_numpy(Planet.wgs84(), **{**BASE, **bad})
        assert str(got.value) == str(want.value)
