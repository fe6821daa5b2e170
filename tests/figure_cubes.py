"""Synthetic cubes with the store's schema for the figure tests: known values, so a test can
read a figure back against the numbers that went in."""
import numpy as np
import xarray as xr


def _ds(coords, data_vars, **attrs):
    """Dataset from {dim: (values, units, long_name)} and {var: (dims, array, units)}."""
    c = {d: xr.DataArray(np.asarray(v), dims=(d,), attrs={"units": u, "long_name": ln})
         for d, (v, u, ln) in coords.items()}
    dv = {k: xr.DataArray(a, dims=dims, attrs={"units": u}) for k, (dims, a, u) in
          data_vars.items()}
    base = dict(eps_m=2.0, eps_p=100.0, sigma=200e-9, Y=1e5, eta=0.0083, boundary="vacuum-box")
    base.update(attrs)
    return xr.Dataset(dv, coords=c, attrs=base)


LAT = (["sc", "bcc", "fcc", "random"], "", "lattice")
BND = (["tinfoil", "vacuum-box"], "", "boundary")


def _status(shape, bad_index=None):
    s = np.full(shape, "converged", dtype=object)
    if bad_index is not None:
        s[bad_index] = "clamped"
    return s


def cube_fig6(name="fig6"):
    E = np.array([0, 50e6, 100e6, 150e6, 200e6, 250e6])
    seeds = np.arange(2)
    sign = np.array([-1.0, 2.0, 1.0, -1.5])[:, None, None, None]
    b = np.array([1.0, 0.5])[None, :, None, None]
    strain = 1e-4 * sign * b * (E[None, None, :, None] / 250e6) ** 2 * (1 + 0.05 * seeds)
    strain = np.broadcast_to(strain, (4, 2, 6, 2)).copy()
    return _ds({"lattice": LAT, "boundary": BND, "E": (E, "V/m", "applied field"),
                "seed": (seeds, "", "seed")},
               {"strain": (("lattice", "boundary", "E", "seed"), strain, "1"),
                "strain_err": (("lattice", "boundary", "E", "seed"), 1e-6 + 0 * strain, "1"),
                "status": (("lattice", "boundary", "E", "seed"),
                           _status(strain.shape, (0, 0, 5, 1)), ""),
                "strain_maxwell": (("E",), -4.42e-17 * E**2, "1")}, name=name)


def cube_fig7():
    E = np.linspace(0, 250e6, 6)
    eta = np.array([0.0083, 0.064])
    s = 1e-4 * (eta[:, None] / 0.0083) * (E[None] / 250e6) ** 2
    return _ds({"eta": (eta, "", "volume fraction"), "E": (E, "V/m", "field")},
               {"strain": (("eta", "E"), s, "1"), "strain_err": (("eta", "E"), 0.1 * s, "1")},
               lattice="bcc")


def cube_fig8():
    delta = np.linspace(0, 1.4, 8)
    seeds = np.arange(3)
    base = np.array([-1.0, 1.0, 0.5, -2.0])[:, None, None]
    s = 1e-4 * (base * np.cos(delta)[None, :, None] + 0.01 * seeds[None, None, :])
    return _ds({"lattice": LAT, "delta": (delta, "sigma", "randomness"),
                "seed": (seeds, "", "seed")},
               {"strain": (("lattice", "delta", "seed"), s, "1"),
                "strain_err": (("lattice", "delta", "seed"), 1e-6 + 0 * s, "1")}, E=250e6)


def cube_fig9():
    ell = np.linspace(0.4, 2.5, 43)
    seeds = np.arange(2)
    shapes = np.stack([-(1 / ell**3) + 0.5 * np.sqrt(ell),
                       (ell - 0.8) * (ell - 1.6) * (ell - 2.0),
                       (ell - 0.6) * (ell - 1.2) * (ell - 2.2),
                       -0.2 + 0.1 * ell])
    U = 1e-22 * np.broadcast_to(shapes[:, None, :, None], (4, 3, 43, 2)).copy()
    return _ds({"lattice": LAT, "boundary": (["tinfoil", "vacuum-box", "vacuum-box-center"], "",
                                             "boundary"),
                "ell": (ell, "", "c/a"), "seed": (seeds, "", "seed")},
               {"U_el": (("lattice", "boundary", "ell", "seed"), U, "J")}, E=1e6)


def cube_fig10(with_pd=True):
    ell = np.linspace(0.4, 2.5, 22)
    lat = (["sc", "bcc", "fcc"], "", "lattice")
    U = np.stack([-(1 / ell**3) + 0.5 * np.sqrt(ell),
                  (ell - 0.8) * (ell - 1.6) * (ell - 2.0),
                  (ell - 0.6) * (ell - 1.2) * (ell - 2.2)])
    pd = -np.gradient(U, ell, axis=1)
    s = 1e-4 * pd[:, None, :] * np.ones((1, 2, 1))
    dv = {"strain": (("lattice", "boundary", "ell"), s, "1"),
          "strain_err": (("lattice", "boundary", "ell"), 1e-6 + 0 * s, "1")}
    if with_pd:
        dv["strain_pd"] = (("lattice", "boundary", "ell"), 1.1 * s, "1")
    else:
        dv["U_el"] = (("lattice", "boundary", "ell"), 1e-22 * U[:, None, :] * np.ones((1, 2, 1)),
                      "J")
    return _ds({"lattice": lat, "boundary": BND, "ell": (ell, "", "c/a")}, dv, E=250e6)


def cube_fig11():
    return _ds({"lattice": (["sc", "bcc", "fcc"], "", "lattice")},
               {"E_c": (("lattice",), np.array([480e6, 520e6, 600e6]), "V/m")})


def cube_fig5():
    t = np.linspace(0, 1e-4, 200)
    s = 0.12 * (1 - np.exp(-t / 2e-5))
    return _ds({"time": (t, "s", "time")},
               {"P_z": (("time",), 10 * np.exp(-t / 2e-5), "Pa"),
                "P_xy": (("time",), -10 * np.exp(-t / 2e-5), "Pa"),
                "strain_t": (("time",), s, "1"), "strain": ((), s[-1], "1")},
               lattice="fcc", E=200e6)


def cube_fig4():
    # A small BCC block, final = start stretched by 1e-4 along z at constant volume.
    n, rp = 3, 1e-6
    g = np.arange(n) * rp
    sc = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    p0 = np.concatenate([sc, sc + rp / 2]) + rp / 4
    box0 = np.full(3, n * rp)
    lam = 1 + 1e-4
    f = np.array([lam ** -0.5, lam ** -0.5, lam])
    p1 = p0 * f
    return _ds({"atom": (np.arange(len(p0)), "", "particle"), "xyz": (["x", "y", "z"], "", "axis")},
               {"positions_start": (("atom", "xyz"), p0, "m"),
                "positions_final": (("atom", "xyz"), p1, "m"),
                "box_start": (("xyz",), box0, "m"), "box_final": (("xyz",), box0 * f, "m"),
                "mu": ((), 1e-25, "C m"), "strain": ((), 1e-4, "1")},
               lattice="bcc", E=250e6)


def cube_convergence():
    # The convergence scene's variables: error falls as the target accuracy, time grows as log.
    acc = np.array([1e-3, 1e-4, 1e-5, 1e-6, 1e-7])
    lat = (["bcc", "random"], "", "lattice")
    t = np.array([1.0, 3.0])[:, None] * 1e-3 * (1 + np.log10(1 / acc))[None]
    err = np.array([1.0, 2.0])[:, None] * acc[None] * 1e-12
    return _ds({"lattice": lat, "accuracy": (acc, "1", "target relative accuracy")},
               {"time_per_eval": (("lattice", "accuracy"), t, "s"),
                "wall_time": (("lattice", "accuracy"), 5 * t, "s"),
                "force_rms_error": (("lattice", "accuracy"), err, "N"),
                "force_rms_error_est": (("lattice", "accuracy"), 1.5 * err, "N"),
                "energy_error": (("lattice", "accuracy"), 1e-3 * err, "J")},
               reference_accuracy=1e-9)


def cube_solver_convergence():
    method = (["quasistatic", "md"], "", "solver")
    acc = np.array([1e-3, 1e-5])
    t = np.array([[1.0, 2.0], [10.0, 20.0]])
    s = 1e-4 + np.array([[1e-7, 1e-9], [1e-6, 1e-8]])
    return _ds({"method": method, "accuracy": (acc, "1", "accuracy")},
               {"wall_time": (("method", "accuracy"), t, "s"),
                "strain": (("method", "accuracy"), s, "1")})


def cube_stability():
    Y = np.array([1e5, 3e9])
    E = np.array([250e6, 600e6])
    st = np.array([["converged", "clamped"], ["converged", "not-converged"]], dtype=object)
    msg = np.array([["", "dipoles touched at t=3 ns"], ["", "max iterations"]], dtype=object)
    return _ds({"Y": (Y, "Pa", "modulus"), "E": (E, "V/m", "field")},
               {"status": (("Y", "E"), st, ""), "message": (("Y", "E"), msg, ""),
                "strain": (("Y", "E"), np.array([[1e-4, np.nan], [1e-8, 2e-8]]), "1")})


CUBES = {
    "fig4": cube_fig4, "fig5": cube_fig5, "fig6": cube_fig6, "fig7": cube_fig7,
    "fig8": cube_fig8, "fig9": cube_fig9, "fig10": cube_fig10, "fig11": cube_fig11,
    "paper-scale": lambda: cube_fig6("paper-scale"), "convergence": cube_convergence,
    "stability": cube_stability,
}
"""Figure name -> synthetic cube, for the figures whose tests in this file draw them."""


def cube_design_map():
    """The design scene's variables over lattice x boundary x eta x eps_p x ell: SC unstable at
    ell = 1 (E_onset = 0), BCC and FCC with a finite onset; one task failed."""
    lat = (["sc", "bcc", "fcc"], "", "lattice")
    bnd = (["tinfoil", "vacuum-box"], "", "boundary")
    eta = (np.array([0.01, 0.1]), "1", "volume fraction")
    eps_p = (np.array([20.0, 200.0]), "1", "particle permittivity")
    ell = (np.array([0.8, 1.0, 1.25]), "1", "c/a")
    dims = ("lattice", "boundary", "eta", "eps_p", "ell")
    shape = (3, 2, 2, 2, 3)
    sign = np.array([-1.0, 1.0, 0.5])[:, None, None, None, None]
    e = eta[0][None, None, :, None, None]
    p = eps_p[0][None, None, None, :, None] / 20
    l = ell[0][None, None, None, None, :]
    coef = 1e-20 * sign * e * p * (1 + 0.2 * (l - 1)) * np.ones(shape)
    maxwell = -4e-17 * e / 0.01 * np.ones(shape)
    onset = 5e8 / e * 0.01 * np.ones(shape) * (1 + 0.1 * l)
    status = np.full(shape, "converged", dtype=object)
    onset[0, :, :, :, 1] = 0.0
    status[0, :, :, :, 1] = "unstable"
    status[2, 1, 1, 1, 2] = "failed"
    return _ds({"lattice": lat, "boundary": bnd, "eta": eta, "eps_p": eps_p, "ell": ell},
               {"strain_coefficient": (dims, coef, "m2 V-2"),
                "strain_coefficient_err": (dims, 1e-3 * np.abs(coef), "m2 V-2"),
                "strain_coefficient_maxwell": (dims, maxwell, "m2 V-2"),
                "E_onset": (dims, onset, "V/m"), "strain_onset": (dims, coef * onset**2, "1"),
                "onset_mode": (dims, np.ones(shape), "1"), "status": (dims, status, "")},
               n_cells=3)


def cube_orthorhombic():
    """lateral_ratio over lattice x delta x ell x E: zero on the perfect lattices, growing with
    E on the displaced ones; one task clamped."""
    E = np.array([50e6, 100e6, 150e6])
    dims = ("lattice", "delta", "ell", "E")
    shape = (2, 2, 2, 3)
    ratio = np.zeros(shape)
    ratio[:, 1] = 2e-3 * (E / 150e6) ** 2
    status = np.full(shape, "converged", dtype=object)
    status[1, 1, 1, 2] = "clamped"
    return _ds({"lattice": (["bcc", "fcc"], "", "lattice"),
                "delta": (np.array([0.0, 0.5]), "1", "randomness"),
                "ell": (np.array([0.7, 1.0]), "1", "c/a"), "E": (E, "V/m", "field")},
               {"lateral_ratio": (dims, ratio, "1"),
                "lateral_ratio_err": (dims, 1e-5 + 0 * ratio, "1"),
                "status": (dims, status, "")}, Y=300.0, n_cells=3)


def cube_spring_laws():
    """strain over lattice x springs x E, quadratic in E, the FENE SC task at the top field
    without an equilibrium."""
    E = np.array([0.0, 100e6, 200e6, 300e6])
    dims = ("lattice", "springs", "E")
    s = (1e-3 * np.array([-1.0, 1.0])[:, None, None] * np.array([1.0, 0.8])[None, :, None]
         * (E / 300e6) ** 2)
    status = np.full(s.shape, "converged", dtype=object)
    status[0, 1, 3] = "not-converged"
    return _ds({"lattice": (["sc", "bcc"], "", "lattice"),
                "springs": (["hookean", "fene"], "", "spring law"), "E": (E, "V/m", "field")},
               {"strain": (dims, s, "1"), "strain_err": (dims, 1e-7 + 0 * s, "1"),
                "status": (dims, status, "")}, Y=300.0, n_cells=4)


def cube_clamping():
    """E_first_contact over N x seed (random composites), a seed without contact."""
    rng = np.random.default_rng(0)
    v = np.vstack([rng.normal(250e6, 40e6, 8), rng.normal(160e6, 20e6, 8)])
    v[0, 3] = np.nan
    st = np.where(np.isfinite(v), "contact", "converged").astype(object)
    ds = _ds({"N": (np.array([128, 512]), "1", "particles"),
              "seed": (np.arange(8), "1", "seed")},
             {"E_first_contact": (("N", "seed"), v, "V/m"), "status": (("N", "seed"), st, "")},
             E=450e6, boundary="tinfoil", lattice="random")
    return ds


def cube_user_strain(name="my-campaign"):
    """A user's strain campaign: strain along E for two lattices (one panel), 2 seeds."""
    E = np.array([50e6, 150e6, 250e6])
    seeds = np.arange(2)
    s = (2e-6 * np.array([1.0, -1.0])[:, None, None] * (E[None, :, None] / 250e6) ** 2
         * (1 + 0.01 * seeds))
    dims = ("lattice", "E", "seed")
    return _ds({"lattice": (["bcc", "sc"], "", "lattice"), "E": (E, "V/m", "field"),
                "seed": (seeds, "1", "seed")},
               {"strain": (dims, s, "1"), "status": (dims, np.full(s.shape, "converged",
                                                                    dtype=object), "")},
               campaign=name, boundary="tinfoil")


ALL_CUBES = {**CUBES, "design-map": cube_design_map, "orthorhombic": cube_orthorhombic,
             "spring-laws": cube_spring_laws, "clamping": cube_clamping,
             "my-campaign": cube_user_strain}
"""Every registered figure but the random-composite ones (tests/test_finite_size.py and
tests/test_figures_poly.py draw those from their own cubes), and a user's campaign."""


# ------------------------------------------------------------------ the strong regime (issue 17)
STRONG_E = np.array([0.0, 50e6, 100e6, 150e6, 200e6, 250e6])
STRONG_Y = np.array([300.0, 1e5])


def _g_independent(E, Y, eta=0.0083, eps_p=100.0, eps_m=2.0, sigma=200e-9):
    """rho^2 mu^2 / (4 pi eps0 eps_m Y), written out here from its definition (not the kernel's)."""
    eps0 = 8.8541878128e-12
    R = sigma / 2
    rho = eta / (4 / 3 * np.pi * R ** 3)
    mu = 4 * np.pi * eps0 * R ** 3 * (eps_p - eps_m) / (eps_p + 2 * eps_m) * np.asarray(E)
    return rho ** 2 * mu ** 2 / (4 * np.pi * eps0 * eps_m * np.asarray(Y))


def cube_fig6_strong(name="fig6-strong", with_coupling=True):
    """lattice (sc, bcc, fcc, random) x Y (300 Pa, 0.1 MPa) x E (0-250 MV/m) x seed (4).

    Known values: at Y = 300 Pa, 250 MV/m the random seeds are contact (-10 %, -20 %),
    converged (+5 %) and not-converged (a poison +90 % that no mean may hold); the lattices are
    seed-free (one task key for all seeds); strain_err 1e-3 everywhere; the structure of the
    random seeds there: cluster_fraction 0.6, 0.4, 0 (and 0.99 poison), n_contacts 64, 32, 0.
    A random first contact at 150 MV/m (E_first_contact 140 MV/m in seed 0)."""
    lat = ["sc", "bcc", "fcc", "random"]
    seeds = np.arange(4)
    shape = (4, 2, 6, 4)
    dims = ("lattice", "Y", "E", "seed")
    x = (STRONG_E / 250e6) ** 2
    base = np.array([-0.5, 0.2, 0.1, -0.3])[:, None, None, None]
    soft = (1e5 / STRONG_Y)[None, :, None, None] * 3e-4
    strain = np.broadcast_to(base * soft * x[None, None, :, None], shape).copy()
    strain[3] *= (1 + 0.1 * seeds)[None, None, :]
    status = np.full(shape, "converged", dtype=object)
    nc = np.zeros(shape)
    frac = np.zeros(shape)
    cos2 = np.full(shape, np.nan)
    extent = np.full(shape, np.nan)
    spans = np.zeros(shape)
    efc = np.full(shape, np.nan)
    status[3, 0, 3:, :3] = "contact"                   # random, soft matrix, 150-250 MV/m
    nc[3, 0, 3:, :3] = [20.0, 10.0, 5.0]
    frac[3, 0, 3:, :3] = [0.3, 0.2, 0.1]
    cos2[3, 0, 3:, :3] = 0.9
    extent[3, 0, 3:, :3] = 3.0
    efc[3, 0, 3:, 0] = 140e6
    efc[3, 0, 3:, 1:3] = 150e6
    i = (3, 0, 5)
    strain[i] = [-0.10, -0.20, 0.05, 0.90]
    status[i] = ["contact", "contact", "converged", "not-converged"]
    nc[i] = [64.0, 32.0, 0.0, 99.0]
    frac[i] = [0.6, 0.4, 0.0, 0.99]
    cos2[i] = [0.95, 0.85, np.nan, 0.1]
    extent[i] = [5.0, 4.0, np.nan, 50.0]
    spans[i] = [1.0, 0.0, 0.0, 1.0]
    efc[i] = [140e6, 150e6, np.nan, 100e6]
    keys = np.array([[[[f"{l}-{y}-{e}" + (f"-{s}" if l == "random" else "") for s in seeds]
                       for e in range(6)] for y in range(2)] for l in lat], dtype=object)
    dv = {"strain": (dims, strain, "1"), "strain_err": (dims, 1e-3 + 0 * strain, "1"),
          "status": (dims, status, ""), "task_key": (dims, keys, ""),
          "n_contacts": (dims, nc, "1"), "cluster_fraction": (dims, frac, "1"),
          "contact_cos2": (dims, cos2, "1"), "mean_extent_z": (dims, extent, "1"),
          "spans_z": (dims, spans, "1"), "E_first_contact": (dims, efc, "V/m")}
    if with_coupling:
        g = _g_independent(STRONG_E[None, :], STRONG_Y[:, None])
        dv["coupling"] = (dims, np.broadcast_to(g[None, :, :, None], shape).copy(), "1")
    return _ds({"lattice": (lat, "", "lattice"), "Y": (STRONG_Y, "Pa", "modulus"),
                "E": (STRONG_E, "V/m", "field"), "seed": (seeds, "", "seed")}, dv,
               name=name, N=128, boundary="tinfoil", method="quasistatic")


def cube_fig6_strong_md():
    """The md cross-check of cube_fig6_strong: random and BCC at the soft matrix, 2 seeds, 3
    fields; random at 250 MV/m contact -12 % and -18 %."""
    E = np.array([50e6, 150e6, 250e6])
    seeds = np.arange(2)
    dims = ("lattice", "Y", "E", "seed")
    shape = (2, 1, 3, 2)
    strain = np.zeros(shape)
    strain[0, 0] = 0.2 * 0.09 * (E / 250e6)[:, None] ** 2
    strain[1, 0, 2] = [-0.12, -0.18]
    status = np.full(shape, "converged", dtype=object)
    status[1, 0, 2] = "contact"
    keys = np.array([[[[f"md-{l}-{e}" + (f"-{s}" if l else "") for s in seeds] for e in range(3)]]
                     for l in range(2)], dtype=object)
    return _ds({"lattice": (["bcc", "random"], "", "lattice"), "Y": (np.array([300.0]), "Pa", "Y"),
                "E": (E, "V/m", "field"), "seed": (seeds, "", "seed")},
               {"strain": (dims, strain, "1"), "strain_err": (dims, 2e-3 + 0 * strain, "1"),
                "status": (dims, status, ""), "task_key": (dims, keys, ""),
                "n_contacts": (dims, np.where(status == "contact", 40.0, 0.0), "1"),
                "cluster_fraction": (dims, np.where(status == "contact", 0.5, 0.0), "1")},
               name="fig6-strong-md", N=128, method="md", boundary="tinfoil")


def cube_coupling():
    """The coupling campaign's cube: BCC and random x both moduli x 13 fields (the second half
    the first times sqrt(300 Pa / 0.1 MPa), so every stiff point has a soft twin at equal g) x
    2 seeds; strain = 0.5 g below g = 1e-3 (contact-free), -2 g (contact) above, at both
    moduli."""
    E1 = np.array([25e6, 50e6, 100e6, 150e6, 200e6, 250e6])
    E = np.concatenate([[0.0], E1, E1 * np.sqrt(300 / 1e5)])
    Y = STRONG_Y
    g = _g_independent(E[None, :], Y[:, None])                       # (Y, E)
    seeds = np.arange(2)
    dims = ("lattice", "Y", "E", "seed")
    shape = (2, 2, len(E), 2)
    contact = np.broadcast_to((g > 1e-3)[None, :, :, None], shape)
    gg = np.broadcast_to(g[None, :, :, None], shape)
    strain = np.where(contact, -2.0 * gg, 0.5 * gg) * np.array([1.0, 1.5])[:, None, None, None]
    status = np.where(contact, "contact", "converged").astype(object)
    keys = np.array([[[[f"{l}-{y}-{e}" + (f"-{s}" if l else "") for s in seeds]
                       for e in range(len(E))] for y in range(2)] for l in range(2)],
                    dtype=object)
    return _ds({"lattice": (["bcc", "random"], "", "lattice"), "Y": (Y, "Pa", "modulus"),
                "E": (E, "V/m", "field"), "seed": (seeds, "", "seed")},
               {"strain": (dims, strain, "1"), "strain_err": (dims, 1e-9 + 0 * strain, "1"),
                "status": (dims, status, ""), "task_key": (dims, keys, ""),
                "n_contacts": (dims, np.where(contact, 10.0, 0.0), "1"),
                "coupling": (dims, gg.copy(), "1")},
               name="coupling", N=128, boundary="tinfoil", method="quasistatic")


ALL_CUBES.update({"fig6-strong": cube_fig6_strong, "coupling": cube_coupling,
                  "fig6-strong-md": cube_fig6_strong_md})
