"""Finite-size analysis of linear-response cubes (scene ``linear``): seed statistics, the
extrapolation of Sigma/E^2 to N -> infinity, and Sigma/E^2 against disorder delta.

Reads cubes only (no kernel calls). Three parts of the strain coefficient [m^2/V^2] are
analysed alike (:data:`PARTS`): the total Sigma/E^2 and its frozen-structure and relaxation
parts (kernel.linear).

Seed statistics (:func:`seed_statistics`): per grid point (N, boundary, lattice, delta, ...),
the mean over the seeds whose status is ``converged`` and whose value is finite, its standard
error (sample standard deviation / sqrt(n)), and the count of the seeds left out, by status.
Nothing is averaged silently: ``n_excluded`` is part of every result and of the printed report.
The per-task error estimate of kernel.linear (Ewald truncation and CG, ~1e-4 of the values on
the paper's parameters) is reported beside the seed error (``task_err``), not added to it.

Leading finite-size correction (docs/random-composites.md derives it). A periodic random sample
has no surface; its intensive averages differ from the bulk by the periodic images and by the
discrete k-sum of the correlations, each O(1/N) when the correlations are short-ranged in real
space and the summand is bounded at k -> 0: the dipolar stress of the frozen structure is a
sum over k of an angular factor times the structure factor (bounded), and the relaxation term
f.K^+.F couples two force fields whose Fourier transforms both vanish like k at small k
(Newton's third law for the spring and the dipolar pair forces), so the network Green's function
K^+ ~ 1/k^2 leaves a bounded summand. Each particle's interaction with its own periodic images
alone adds the SC lattice coefficient over N to the frozen part. Slower candidates (N^-1/3 of a surface-like term, as for
hydrodynamic 1/L corrections of diffusion; N^-2/3) and a second order (1/N + 1/N^2) are fitted
beside it; the choice is made by the data (:func:`choose`: the smallest Akaike criterion
chi^2 + 2 k, keeping the derived 1/N unless another model beats it by more than 2), and
models that fit acceptably but extrapolate differently are all quoted.

Fits (:func:`fit_finite_size`): weighted linear least squares of y(N) = S_inf + sum_j a_j N^-p_j
with weights 1 / s.e.^2 from the seeds; the parameter covariance (A^T W A)^-1, scaled by
chi^2/dof when that exceeds 1 (then the sign probability uses Student's t with dof degrees of
freedom instead of the normal distribution).

Usage: ``python -m pipeline.analysis.finite_size_report [--results DIR] [--n-min N]`` prints the
tables of the stored ``finite-size`` and ``finite-size-disorder`` cubes.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import xarray as xr
from scipy import stats as _stats

from kernel.constants import DEFAULT_BOUNDARY, EPS0

from pipeline.analysis.cubes import param, zero_crossings
from pipeline.analysis.seeds import (PARTS, boundary_groups, excluded_text,  # noqa: F401
                                     group_label, seed_statistics)  # (the analysis as fs.*)

MODELS = {"1/N": (1.0,), "N^-2/3": (2.0 / 3.0,), "N^-1/3": (1.0 / 3.0,),
          "1/N + 1/N^2": (1.0, 2.0)}
"""Finite-size models: name -> exponents p_j of y = S_inf + sum_j a_j N^-p_j."""

ACCEPTABLE_P = 0.05
"""A fit is acceptable when its chi^2 p-value is at least this."""

PREFERRED = "1/N"
"""The leading correction derived for a periodic sample (module docstring)."""

AIC_EVIDENCE = 2.0
"""Akaike-criterion margin by which another model must beat the preferred one to replace it
(a difference below 2 is no evidence either way)."""




# --- fits ------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Fit:
    """Weighted least-squares fit y = S_inf + sum_j a_j N^-p_j (:func:`fit_finite_size`).

    S_inf, S_inf_err [units of y]: the N -> infinity value and its standard error (covariance
    scaled by chi2/dof when > 1: ``scaled``); coefficients (S_inf, a_1, ...) and their
    covariance ``cov``; chi2, dof and the p-value of chi2 (before any scaling); sizes: the N
    fitted."""

    model: str
    exponents: tuple
    coefficients: np.ndarray
    cov: np.ndarray
    chi2: float
    dof: int
    p_value: float
    scaled: bool
    sizes: tuple

    @property
    def S_inf(self) -> float:
        return float(self.coefficients[0])

    @property
    def S_inf_err(self) -> float:
        return float(math.sqrt(self.cov[0, 0]))

    @property
    def aic(self) -> float:
        return self.chi2 + 2 * len(self.coefficients)

    @property
    def acceptable(self) -> bool:
        return self.dof > 0 and self.p_value >= ACCEPTABLE_P

    def predict(self, n) -> np.ndarray:
        """The fitted curve at sizes ``n``."""
        x = np.asarray(n, float)
        return self.coefficients[0] + sum(a * x ** -p for a, p in
                                          zip(self.coefficients[1:], self.exponents))

    def sign(self) -> dict:
        """Sign of S_inf with its confidence: ``z`` = S_inf / S_inf_err, the one-sided
        probabilities ``p_positive``, ``p_negative`` (normal, or Student's t with dof degrees
        of freedom when the errors were scaled by chi2/dof) and ``sign`` (+1, -1, or 0 when
        neither probability reaches 0.95)."""
        z = self.S_inf / self.S_inf_err if self.S_inf_err > 0 else math.copysign(math.inf,
                                                                                 self.S_inf)
        dist = _stats.t(self.dof) if self.scaled and self.dof > 0 else _stats.norm()
        p_pos = float(dist.cdf(z))
        sign = 1 if p_pos >= 0.95 else (-1 if 1 - p_pos >= 0.95 else 0)
        return {"z": float(z), "p_positive": p_pos, "p_negative": 1 - p_pos, "sign": sign}


def fit_finite_size(N, y, err, exponents=(1.0,), *, model: str | None = None) -> Fit:
    """Weighted least squares of y(N) = S_inf + sum_j a_j N^-p_j.

    Parameters
    ----------
    N : sizes (particles). y : values at each size. err : their standard errors (> 0), the
        weights are 1/err^2. exponents : the p_j. Points with a non-finite y or err are dropped.

    Returns
    -------
    :class:`Fit`. Raises ValueError with fewer points than parameters.
    """
    N, y, err = (np.asarray(a, float).ravel() for a in (N, y, err))
    ok = np.isfinite(N) & np.isfinite(y) & np.isfinite(err) & (err > 0)
    N, y, err = N[ok], y[ok], err[ok]
    k = 1 + len(exponents)
    if len(N) < k:
        raise ValueError(f"{len(N)} usable sizes for a {k}-parameter fit")
    A = np.column_stack([np.ones_like(N)] + [N ** -p for p in exponents]) / err[:, None]
    b = y / err
    coef, *_ = np.linalg.lstsq(A, b, rcond=None)
    cov = np.linalg.inv(A.T @ A)
    chi2 = float(np.sum((A @ coef - b) ** 2))
    dof = len(N) - k
    p = float(_stats.chi2.sf(chi2, dof)) if dof > 0 else float("nan")
    scaled = dof > 0 and chi2 / dof > 1
    if scaled:
        cov = cov * (chi2 / dof)
    return Fit(model or " + ".join(f"N^-{p:g}" for p in exponents), tuple(exponents), coef, cov,
               chi2, dof, p, scaled, tuple(int(n) for n in N))


def fit_models(N, y, err, models=MODELS) -> dict:
    """:func:`fit_finite_size` for every model (name -> Fit; models with too few points are
    left out)."""
    fits = {}
    for name, exps in models.items():
        try:
            fits[name] = fit_finite_size(N, y, err, exps, model=name)
        except ValueError:
            continue
    return fits


def choose(fits: dict, preferred: str = PREFERRED):
    """The model the data prefer. The Akaike criterion chi^2 + 2 k ranks the fits; the derived
    leading correction ``preferred`` is kept unless another model's criterion is lower by more
    than AIC_EVIDENCE (the data then favour it; within that margin they cannot tell the models
    apart). Returns (name, others): ``others`` the names of the other ACCEPTABLE fits whose
    S_inf differs from the chosen one's by more than their combined standard error (quote them
    too)."""
    if not fits:
        raise ValueError("no fit to choose from")
    best = min(fits, key=lambda m: fits[m].aic)
    if preferred in fits and fits[preferred].aic - fits[best].aic <= AIC_EVIDENCE:
        best = preferred
    b = fits[best]
    others = [m for m, f in fits.items() if m != best and f.acceptable
              and abs(f.S_inf - b.S_inf) > math.hypot(f.S_inf_err, b.S_inf_err)]
    return best, others


def model_spread(ex: "Extrapolation") -> float:
    """Largest |S_inf - S_inf(chosen)| over the acceptable fits: the model uncertainty of the
    extrapolated value [units of y] (0 when only the chosen fit is acceptable)."""
    b = ex.best.S_inf
    return max([abs(f.S_inf - b) for f in ex.fits.values() if f.acceptable], default=0.0)


@dataclass(frozen=True)
class Extrapolation:
    """The fits of one part and boundary: ``fits`` (model -> Fit), the ``chosen`` model, the
    acceptable models that disagree with it (``disagree``), and the smallest N fitted."""

    part: str
    boundary: str | None
    fits: dict
    chosen: str
    disagree: list
    n_min: int

    @property
    def best(self) -> Fit:
        return self.fits[self.chosen]


def extrapolate(stats: xr.Dataset, part: str, boundary=None, *, n_min: int = 0,
                models=MODELS) -> Extrapolation:
    """Fit every model to ``stats`` (:func:`seed_statistics` of a cube with an ``N`` dim) for
    one part and boundary, over the sizes N >= n_min."""
    sel = {"part": part}
    if boundary is not None and "boundary" in stats.dims:
        sel["boundary"] = boundary
    s = stats.sel(sel)
    N = np.asarray(s["N"].values, float)
    keep = N >= n_min
    fits = fit_models(N[keep], np.asarray(s["mean"].values)[keep],
                      np.asarray(s["sem"].values)[keep], models)
    chosen, others = choose(fits)
    return Extrapolation(part, boundary, fits, chosen, others, int(N[keep].min()))


# --- closed forms from stored parameters -----------------------------------------------------

def correlation_hole_coefficient(ds: xr.Dataset) -> float:
    """The correlation-hole mean field of the frozen random structure in tin-foil [m^2/V^2]:
    Sigma_frozen / E^2 = -rho^2 mu^2 / (5 eps0 eps_m Y_relaxed E^2), rho = eta / (pi sigma^3/6)
    (docs/random-composites.md derives it), from the cube's stored mu, Y_relaxed (seed means
    of converged tasks) and its fixed E, eta, sigma, eps_m."""
    E = float(param(ds, "E"))
    eta, sigma, eps_m = (float(param(ds, n)) for n in ("eta", "sigma", "eps_m"))
    ok = ds["status"].astype(str) == "converged"
    mu = float(ds["mu"].where(ok).mean())
    Y = float(ds["Y_relaxed"].where(ok).mean())
    rho = eta / (math.pi * sigma**3 / 6)
    return -rho**2 * mu**2 / (5 * EPS0 * eps_m * Y * E**2)


# --- disorder --------------------------------------------------------------------------------

def pooled_reference(ds: xr.Dataset, lattice="random", part="total", boundary=DEFAULT_BOUNDARY,
                     delta=None):
    """Mean and standard error of one part of ``lattice`` over every converged seed of a
    disorder cube, at one ``delta`` or pooled over all (None). A displaced random structure
    keeps the 14-neighbour network of its undisplaced positions (kernel.springs), so only
    delta = 0 is a plain random composite (:func:`delta_trend` tests the pooling). Returns
    (mean, sem, n_used, n_excluded)."""
    sel = {"lattice": lattice}
    if "boundary" in ds[PARTS[part]].dims:
        sel["boundary"] = boundary
    da = ds[PARTS[part]].sel(sel).astype(float)
    status = ds["status"].sel(lattice=lattice)
    if delta is not None:
        da, status = da.sel(delta=delta), status.sel(delta=delta)
    ok = (status.astype(str) == "converged") & np.isfinite(da)
    v = np.asarray(da.where(ok).values, float).ravel()
    v = v[np.isfinite(v)]
    n_ex = int((~ok).sum())
    if v.size < 2:
        return float("nan"), float("nan"), int(v.size), n_ex
    return float(v.mean()), float(v.std(ddof=1) / math.sqrt(v.size)), int(v.size), n_ex


def reference_of(ds: xr.Dataset, part="total", boundary=DEFAULT_BOUNDARY):
    """The random composite of a disorder cube: at delta = 0 when the axis has it (a plain
    random composite), else pooled over delta. Returns (mean, sem, n_used, n_excluded,
    delta or NaN when pooled)."""
    deltas = np.asarray(ds["delta"].values, float) if "delta" in ds.dims else np.array([])
    if deltas.size and np.any(deltas == 0):
        return (*pooled_reference(ds, part=part, boundary=boundary, delta=0.0), 0.0)
    return (*pooled_reference(ds, part=part, boundary=boundary), float("nan"))


def delta_trend(stats: xr.Dataset, lattice="random", part="total",
                boundary=DEFAULT_BOUNDARY) -> Fit:
    """Weighted straight line y = c + b delta through the seed means of ``lattice`` (a Fit
    with exponent -1: coefficients (c, b)); its chi2 against a constant tests whether pooling
    over delta is allowed."""
    sel = {"lattice": lattice, "part": part}
    if "boundary" in stats.dims:
        sel["boundary"] = boundary
    s = stats.sel(sel)
    return fit_finite_size(s["delta"].values, s["mean"].values, s["sem"].values, (-1.0,),
                           model="linear in delta")


def crossing(x, mean, sem, *, draws: int = 4000, seed: int = 0) -> dict:
    """Where a seed-mean curve crosses zero, with its uncertainty.

    ``x_mean``: the first crossing of the mean curve (linear interpolation; NaN when none);
    from a parametric bootstrap (each point drawn from a normal of its mean and s.e.,
    ``draws`` times, fixed RNG ``seed``): ``fraction`` of draws with a crossing, the median
    ``x_median`` and half the 16-84 % range ``x_err`` of their first crossings."""
    x, mean, sem = (np.asarray(a, float) for a in (x, mean, sem))
    first = zero_crossings(x, mean)
    rng = np.random.default_rng(seed)
    s = np.where(np.isfinite(sem), sem, 0.0)
    found = []
    for _ in range(draws):
        c = zero_crossings(x, mean + s * rng.standard_normal(mean.shape))
        if c.size:
            found.append(c[0])
    found = np.asarray(found)
    out = {"x_mean": float(first[0]) if first.size else float("nan"),
           "fraction": found.size / draws, "x_median": float("nan"), "x_err": float("nan")}
    if found.size:
        lo, med, hi = np.percentile(found, [16, 50, 84])
        out.update(x_median=float(med), x_err=float((hi - lo) / 2))
    return out


def approach(x, mean, sem, ref, ref_err, *, z_max: float = 2.0) -> dict:
    """How a curve approaches a reference value: ``z`` = (mean - ref) / combined error at each
    x, and ``x_from``: the smallest x from which every later point is within ``z_max`` of the
    reference (NaN when the last point is not)."""
    x, mean, sem = (np.asarray(a, float) for a in (x, mean, sem))
    z = (mean - ref) / np.hypot(sem, ref_err)
    inside = np.abs(z) <= z_max
    x_from = float("nan")
    for i in range(len(x) - 1, -1, -1):
        if not inside[i]:
            break
        x_from = float(x[i])
    return {"z": z, "x_from": x_from}


# --- report ----------------------------------------------------------------------------------
