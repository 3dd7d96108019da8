"""Cross-code verification of the paper (section IV, VI.A, Fig. 12): flat Earth vs pseudo-flat.

The paper ran the ANF ballistic drop (Mach 2, standard sea level, zero angles and rates,
Δt = 4.4079e-4 s, 200 steps, frozen aero) in POST2 around "a non-rotating planet with a radius
of 1e9 m and a gravitational constant chosen to keep the sea-level gravitational acceleration
equal to the standard acceleration of gravity", against the FUN3D 6DOF Library's flat Earth.
Here both sides are this propagator with the same ANF surrogate aero and constant sea-level air
(``sixdof_jax/data/cases/anf_drop.toml`` and ``anf_drop_pseudo_flat.toml``), so what differs is only
the planet: the errors below are curvature and round-off, nothing else.

Error measures, per step n:

* displacement: the CG displacement from the start in a common local frame: the flat run's
  NED frame, and on the big planet the local-vertical (NED) frame V0 at the start, fixed in
  the (non-rotating) planet: ``Δr = R_V0I (r_I(t) − r_I(0)) − (r_flat(t) − r_flat(0))``.
  Reported as |Δr| and by component (downrange, down).
* orientation: the angle of the rotation between the two attitudes relative to their own
  local verticals, ``angle(R_VB,flat^T R_VB,sphere)`` with ``R_VB = R_VE(lat, lon) R_EI R_IB``
  at each run's current position [rad].

Leading order in 1/R (derived in ``docs/oracles.md``; x downrange, h height above the surface,
z = h0 − h the drop), in V0 axes the sphere's gravity is ``g0 (−x/R, 0, 1 − 2h/R)``:

* horizontal gravity tilt: ``Δẍ = −g0 x/R``, so ``Δx(t) = −(g0/R) ∫0^t (t − s) x(s) ds``
  (≈ −g0 V t³/(6R) = −7.6e-10 m at 88 ms for R = 1e9 m);
* gravity gradient: ``Δz̈ = −2 g0 h/R`` (down positive), ``Δz(t) = −(2 g0/R) ∫0^t (t − s) h(s) ds``;
  zero to 1e-12 m when starting on the surface (h0 = 0, the default), ≈ −g0 h0 t²/R (less
  drop) from a height h0;
* altitude geometry (only in the altitude, not in the Cartesian displacement): the height
  above the sphere at horizontal distance x exceeds the tangent-plane height by x²/(2R)
  (1.8e-6 m at the end for 1e9 m);
* orientation: the local vertical turns with the position by the central angle x/R
  (6.0e-8 rad at the end); the body, which hardly feels the tilt, does not. From a height
  h0 > 0 the weaker gravity also turns the path, and the body that follows it, less, by
  ``(2 g0/R) ∫0^t h/V ds`` (same sense as x/R).

Round-off: the ECI position of the big planet sits 1e9 m from its centre, where a double
resolves ulp(1e9 m) = 1.2e-7 m. Each step adds a few 0.1 mm to the vertical component, rounded
to that grid, so the vertical displacement carries ~1e-7 m of accumulated rounding after a
few steps, growing with R. This, not curvature, dominates |Δr| at 1e9 m; the downrange
component (a small coordinate in ECI, resolved to 1e-14 m) shows the curvature term cleanly and
scales as 1/R (``tests/aero/test_reference_shots.py`` checks it at 1e9 and 4e9 m).

    python benchmarks/cross_code_anf.py [--out out/cross_code] [--radii 1e9 4e9 1.6e10]
                                        [--alt-m 0] [--freeze coefficients|loads|both]

``--freeze``: what a frozen step holds (docs/cfd.md): the paper's coefficients (Q re-evaluated
per stage), FUN3D 6DOF's loads, or both in turn, with a table of how far the two flat runs
are apart.
"""

from __future__ import annotations

import argparse
import dataclasses
import os

import jax
import numpy as np

from sixdof_jax.io import load_case
from sixdof_jax.core.integrate import propagate
from sixdof_jax.env.planet import G0, Planet, R_VE
from sixdof_jax.core.rotations import quat_to_dcm
from sixdof_jax.env.kinematics import geodetic, initial_state

PAPER = {"displacement": (1e-8, 1e-7), "orientation": (1e-7, 1e-4)}


def _double_integral(t, f):
    """∫0^t (t − s) f(s) ds for each sample time, by the trapezoid rule twice."""
    def cumtrapz(y):
        return np.concatenate([[0.0], np.cumsum(0.5 * (y[1:] + y[:-1]) * np.diff(t))])
    return cumtrapz(cumtrapz(f))


def _rotation_angle(R):
    """Angle of rotation matrices (n, 3, 3), accurate for tiny angles (from the skew part)."""
    s = 0.5 * np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0],
                        R[:, 1, 0] - R[:, 0, 1]], axis=1)
    c = 0.5 * (np.trace(R, axis1=1, axis2=2) - 1.0)
    return np.arctan2(np.linalg.norm(s, axis=1), c)


def run_pair(R_m: float, alt_m: float = 0.0, freeze: str = "coefficients"):
    """Flat and pseudo-flat (radius R_m) runs of the ANF drop; errors and predictions."""
    flat_case = load_case("anf_drop")
    pf_case = load_case("anf_drop_pseudo_flat")
    v_NED = np.asarray(flat_case.x0.v_B)  # level, heading north: v_B = v_NED
    zeros = np.zeros(3)

    flat = flat_case.model.planet
    x0_f = initial_state(flat, lat=0.0, lon=0.0, alt=alt_m, v_NED=v_NED, euler=zeros,
                         omega_B=zeros)
    planet = Planet.pseudo_flat(R_m=R_m)
    model_s = dataclasses.replace(pf_case.model, planet=planet)
    x0_s = initial_state(planet, lat=0.0, lon=0.0, alt=alt_m, v_NED=v_NED, euler=zeros,
                         omega_B=zeros)
    kw = dict(dt=flat_case.dt, n_steps=flat_case.n_steps, scheme=flat_case.scheme,
              stop_alt_m=None, freeze=freeze)
    tf = propagate(flat_case.model, x0_f, **kw)
    ts = propagate(model_s, x0_s, **kw)

    t = np.asarray(tf.t)
    r_f = np.asarray(tf.x.r_I)
    d_f = r_f - r_f[0]  # flat: I = E = NED
    r_s = np.asarray(ts.x.r_I)
    R_V0I = np.asarray(R_VE(planet, 0.0, 0.0))  # non-rotating: E = I
    d_s = (r_s - r_s[0]) @ R_V0I.T
    dr = d_s - d_f

    R_VB_f = np.asarray(jax.vmap(quat_to_dcm)(tf.x.att))
    g = jax.vmap(lambda ri: geodetic(planet, ri, 0.0))(ts.x.r_I)
    R_VI = np.asarray(jax.vmap(lambda a, b: R_VE(planet, a, b))(g.lat, g.lon))
    R_VB_s = np.einsum("nij,njk->nik", R_VI, np.asarray(jax.vmap(quat_to_dcm)(ts.x.att)))
    ang = _rotation_angle(np.einsum("nji,njk->nik", R_VB_f, R_VB_s))
    alt_f = -r_f[:, 2]
    d_alt = np.asarray(g.alt) - alt_f

    x = d_f[:, 0]
    h = alt_f
    pred = {
        "tilt_dx": -(G0 / R_m) * _double_integral(t, x),
        "gradient_dz": -(2 * G0 / R_m) * _double_integral(t, h),
        "geometry_dalt": x * x / (2 * R_m),
        "orientation": x / R_m + (2 * G0 / R_m) * np.concatenate(
            [[0.0], np.cumsum(0.5 * (h[1:] + h[:-1]) * np.diff(t))]) / np.linalg.norm(v_NED),
    }
    return dict(R_m=R_m, t=t, step=np.arange(t.size), dr=dr, ang=ang, d_alt=d_alt, x=x,
                pred=pred, ulp=float(np.spacing(R_m + alt_m)), tf=tf, ts=ts)


def table(res, steps=(1, 2, 10, 50, 100, 150, 200)):
    p = res["pred"]
    print(f"\nR = {res['R_m']:.3g} m  (ulp of the ECI position: {res['ulp']:.2e} m)")
    hdr = (f"{'step':>5} {'t [ms]':>7} {'|dr| [m]':>10} {'dx [m]':>10} {'pred tilt':>10} "
           f"{'dz [m]':>10} {'pred grad':>10} {'d alt [m]':>10} {'x^2/2R':>10} "
           f"{'angle[rad]':>10} {'pred':>10}")
    print(hdr)
    print("-" * len(hdr))
    for n in steps:
        n = min(n, res["t"].size - 1)
        dr = res["dr"][n]
        print(f"{n:5d} {1e3 * res['t'][n]:7.2f} {np.linalg.norm(dr):10.2e} {dr[0]:10.2e} "
              f"{p['tilt_dx'][n]:10.2e} {dr[2]:10.2e} {p['gradient_dz'][n]:10.2e} "
              f"{res['d_alt'][n]:10.2e} {p['geometry_dalt'][n]:10.2e} {res['ang'][n]:10.2e} "
              f"{p['orientation'][n]:10.2e}")


def plot(res, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n, p = res["step"], res["pred"]
    tiny = 1e-300
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), constrained_layout=True)
    ax = axes[0]
    ax.semilogy(n, np.linalg.norm(res["dr"], axis=1) + tiny, "k", lw=1.6, label="|Δr| measured")
    ax.semilogy(n, np.abs(res["dr"][:, 0]) + tiny, "C0", lw=1.2,
                label="|Δx| downrange, measured")
    ax.semilogy(n, np.abs(p["tilt_dx"]) + tiny, "C0--", lw=1.2, label="gravity tilt (g/R)∬x")
    ax.semilogy(n, np.abs(res["dr"][:, 2]) + tiny, "C3", lw=0.8, label="|Δz| vertical, measured")
    ax.semilogy(n, np.abs(p["gradient_dz"]) + tiny, "C3--", lw=1.0,
                label="gravity gradient (2g/R)∬h")
    ax.semilogy(n, np.abs(res["d_alt"]) + tiny, "C2", lw=0.8, label="|Δ altitude|, measured")
    ax.semilogy(n, p["geometry_dalt"] + tiny, "C2--", lw=1.0, label="x²/(2R)")
    ax.axhline(res["ulp"], color="0.5", ls=":", label=f"ulp(R) = {res['ulp']:.1e} m")
    ax.axhspan(*PAPER["displacement"], color="0.85", zorder=0, label="paper, Fig. 12")
    ax.set_ylim(1e-14, 1e-4)
    ax.set_xlabel("step")
    ax.set_ylabel("displacement error [m]")
    ax.set_title(f"ANF drop: flat vs R = {res['R_m']:.0e} m")
    ax.legend(fontsize=7, loc="lower right")
    ax = axes[1]
    ax.semilogy(n, res["ang"] + tiny, "k", lw=1.6, label="orientation error, measured")
    ax.semilogy(n, np.abs(p["orientation"]) + tiny, "C1--", lw=1.2,
                label="x/R (local vertical turns) + path term")
    ax.axhspan(*PAPER["orientation"], color="0.85", zorder=0,
               label="paper, Fig. 12 (units not stated)")
    ax.set_ylim(1e-14, 1e-3)
    ax.set_xlabel("step")
    ax.set_ylabel("orientation error [rad]")
    ax.legend(fontsize=7, loc="lower right")
    fig.savefig(path, dpi=130)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="out/cross_code", help="folder for the PNG")
    ap.add_argument("--radii", type=float, nargs="+", default=[1e9, 4e9, 1.6e10],
                    help="pseudo-flat radii [m]; the first is plotted")
    ap.add_argument("--alt-m", type=float, default=0.0,
                    help="initial height on both planets [m] (0: g = g0 on both)")
    ap.add_argument("--freeze", default="coefficients", choices=["coefficients", "loads", "both"],
                    help="what a frozen step holds")
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    if args.freeze == "both":
        by = {}
        for fz in ("coefficients", "loads"):
            print(f"\n===== freeze = {fz} =====")
            by[fz] = _report(args, fz)
        a, b = by["coefficients"], by["loads"]
        dr = np.linalg.norm(np.asarray(a["tf"].x.r_I) - np.asarray(b["tf"].x.r_I), axis=1)
        R_rel = np.einsum("nji,njk->nik", np.asarray(jax.vmap(quat_to_dcm)(a["tf"].x.att)),
                          np.asarray(jax.vmap(quat_to_dcm)(b["tf"].x.att)))
        ang = _rotation_angle(R_rel)
        print("\nflat Earth, freeze = coefficients vs loads (same step, same aero):")
        print(f"{'step':>5} {'|dr| [m]':>10} {'angle [rad]':>12}")
        for n in (1, 10, 50, 100, 200):
            n = min(n, dr.size - 1)
            print(f"{n:5d} {dr[n]:10.2e} {ang[n]:12.2e}")
        return
    _report(args, args.freeze)


def _report(args, freeze):
    results = [run_pair(R, args.alt_m, freeze) for R in args.radii]
    for res in results:
        table(res)

    print("\nscaling with R at the last step (curvature ~ 1/R, round-off ~ R):")
    print(f"{'R [m]':>9} {'dx [m]':>10} {'dx*R':>10} {'angle*R':>10} {'|dz| [m]':>10} "
          f"{'|dz|/ulp':>9}")
    for res in results:
        dx, dz, a = res["dr"][-1, 0], abs(res["dr"][-1, 2]), res["ang"][-1]
        print(f"{res['R_m']:9.2e} {dx:10.3e} {dx * res['R_m']:10.4f} {a * res['R_m']:10.4f} "
              f"{dz:10.2e} {dz / res['ulp']:9.1f}")

    r0 = results[0]
    dmag = np.linalg.norm(r0["dr"], axis=1)[1:]
    print(f"\nR = {r0['R_m']:.0e} m over steps 1-{dmag.size}: |Δr| {dmag.min():.1e} .. "
          f"{dmag.max():.1e} m (paper: {PAPER['displacement'][0]:.0e}-"
          f"{PAPER['displacement'][1]:.0e}); orientation {r0['ang'][1]:.1e} .. "
          f"{r0['ang'].max():.1e} rad (paper: {PAPER['orientation'][0]:.0e}-"
          f"{PAPER['orientation'][1]:.0e}).")
    print("Displacement: ours is the vertical round-off of a position 1e9 m from the planet's "
          "centre (ulp 1.2e-7 m), the paper's order; the curvature signal (downrange, 1e-9 m) "
          "lies under it. Orientation: ours is the pure geometric x/R (6e-8 rad); the paper's "
          "larger 1e-7-1e-4 came from the two CFD runs (roll first: the grid resolves C_LL to "
          "1e-5 only), which a surrogate on both sides does not have.")
    path = os.path.join(args.out, f"cross_code_anf_{freeze}.png")
    plot(r0, path)
    print(f"\nplot: {path}")
    return r0


if __name__ == "__main__":
    from _timing import start_jax  # same folder

    start_jax()
    main()
