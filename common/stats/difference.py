"""The exact highest-density interval of X1 - X2, X1 and X2 independent Betas.

Comparing two formations needs the HDI of the difference of their posteriors. Neither
scipy nor the usual Bayesian packages have it exactly (sample-based HDIs are ~1e-3 off,
enough to flip decisions near a threshold), so it is computed here:

- the density, distribution function and slope of X1 - X2 by Gauss-Legendre quadrature
  over the more concentrated of the two variables, restricted to where both densities
  are positive (so the integrand is smooth);
- the HDI by `beta.solve_hdi` (Newton from the normal approximation, bracketing
  fallback); differences of log-concave Betas are log-concave, so the root is unique.

The fast path, `normal_diff_hdi`, is the normal approximation with an error bound; callers
must use the exact interval wherever an endpoint is within that bound of a threshold.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import special

from cornerfarm.common.errors import InvalidInputError
from cornerfarm.common.stats.beta import (
    _GL_T,
    _GL_W,
    TAIL,
    Array,
    beta_logpdf,
    beta_moments,
    bracket_hdi,
    check_mass,
    check_shape,
    solve_hdi,
)

NORMAL_BOUND_SAFETY = 4.0
"""Factor on the normal approximation's measured error shape (see `normal_diff_hdi`)."""
Z_FITTED = 1.959963984540054
"""The normal quantile of mass 0.95, where the error shape was fitted."""
FAST_PATH_MASSES = (0.001, 0.9999)
"""The HDI masses between which the bound was checked; outside, callers go exact."""

# --------------------------------------------------------------------------- X1 - X2


class _Difference:
    """D = C - B for arrays of Betas C (the more concentrated) and B, by quadrature over C."""

    def __init__(self, ac: Array, bc: Array, ab: Array, bb: Array) -> None:
        self.ac, self.bc, self.ab, self.bb = ac, bc, ab, bb
        self.c_lo = special.betaincinv(ac, bc, TAIL)
        self.c_hi = special.betainccinv(ac, bc, TAIL)
        b_lo = special.betaincinv(ab, bb, TAIL)
        b_hi = special.betainccinv(ab, bb, TAIL)
        self.bounds = (self.c_lo - b_hi, self.c_hi - b_lo)
        self.lbc, self.lbb = special.betaln(ac, bc), special.betaln(ab, bb)
        # Densities of B at its edges, for the boundary terms of the slope (non-zero at a = 1).
        self.fb0 = np.exp(beta_logpdf(np.zeros_like(ab), ab, bb))
        self.fb1 = np.exp(beta_logpdf(np.ones_like(ab), ab, bb))

    def evaluate(self, d: Array, idx: NDArray[np.intp]) -> tuple[Array, Array, Array]:
        """F(d), f(d) and f'(d)/f(d) of D for the elements idx."""
        ac, bc, ab, bb, lbc, lbb = (
            p[idx][:, None] for p in (self.ac, self.bc, self.ab, self.bb, self.lbc, self.lbb)
        )
        c_lo, c_hi = self.c_lo[idx], self.c_hi[idx]
        lo = np.maximum(d, c_lo)
        hi = np.minimum(d + 1.0, c_hi)
        width = np.maximum(hi - lo, 0.0)
        x = 0.5 * (lo + hi)[:, None] + 0.5 * width[:, None] * _GL_T
        w = 0.5 * width[:, None] * _GL_W
        y = np.clip(x - d[:, None], 0.0, 1.0)
        fc = np.exp(beta_logpdf(x, ac, bc, lbc))
        fb = np.exp(beta_logpdf(y, ab, bb, lbb))
        with np.errstate(divide="ignore", invalid="ignore"):
            gb = np.where(fb > 0.0, (ab - 1.0) / y - (bb - 1.0) / (1.0 - y), 0.0)
        inner = np.sum(w * fc * special.betaincc(ab, bb, y), axis=1)
        F = special.betainc(self.ac[idx], self.bc[idx], np.clip(d, 0.0, 1.0)) + inner
        f = np.sum(w * fc * fb, axis=1)
        slope = -np.sum(w * fc * fb * gb, axis=1)
        # Moving limits: x = d (where B = 0) when d > c_lo, x = d + 1 (B = 1) when inside.
        lower_moves = (d > c_lo) & (d < c_hi)
        upper_moves = (d + 1.0 < c_hi) & (d + 1.0 > c_lo)
        acf, bcf = self.ac[idx], self.bc[idx]
        slope -= np.where(lower_moves, np.exp(beta_logpdf(d, acf, bcf)) * self.fb0[idx], 0.0)
        slope += np.where(upper_moves, np.exp(beta_logpdf(d + 1.0, acf, bcf)) * self.fb1[idx], 0.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            g = slope / f
        return np.clip(F, 0.0, 1.0), f, g


def _oriented(a1: Array, b1: Array, a2: Array, b2: Array) -> tuple[_Difference, Array]:
    """The difference with the concentrated variable first, and the sign that restores X1 - X2."""
    _, v1, _, _ = beta_moments(a1, b1)
    _, v2, _, _ = beta_moments(a2, b2)
    flip = v2 < v1
    ac, bc = np.where(flip, a2, a1), np.where(flip, b2, b1)
    ab, bb = np.where(flip, a1, a2), np.where(flip, b1, b2)
    return _Difference(ac, bc, ab, bb), np.where(flip, -1.0, 1.0)


def _diff_params(a1: ArrayLike, b1: ArrayLike, a2: ArrayLike, b2: ArrayLike) -> list[Array]:
    arrs = np.broadcast_arrays(*(np.asarray(p, dtype=float) for p in (a1, b1, a2, b2)))
    out = [p.ravel().copy() for p in arrs]
    check_shape(a1=out[0], b1=out[1], a2=out[2], b2=out[3])
    if any(np.any(p < 1.0) for p in out):
        raise InvalidInputError(
            "the HDI of a difference of Betas needs every parameter >= 1 (log-concave "
            f"densities, one interval); got a1={a1!r}, b1={b1!r}, a2={a2!r}, b2={b2!r}"
        )
    return out


def diff_pdf(x: ArrayLike, a1: float, b1: float, a2: float, b2: float) -> Array:
    """Density of X1 - X2 at x, Xi ~ Beta(ai, bi) independent."""
    return _diff_at(x, a1, b1, a2, b2)[1]


def diff_cdf(x: ArrayLike, a1: float, b1: float, a2: float, b2: float) -> Array:
    """P(X1 - X2 <= x), Xi ~ Beta(ai, bi) independent."""
    return _diff_at(x, a1, b1, a2, b2)[0]


def _diff_at(x: ArrayLike, a1: float, b1: float, a2: float, b2: float) -> tuple[Array, Array]:
    xs = np.asarray(x, dtype=float)
    p = _diff_params(*(np.full(xs.size, v) for v in (a1, b1, a2, b2)))
    diff, sign = _oriented(*p)
    d = sign * xs.ravel()
    F, f, _ = diff.evaluate(d, np.arange(d.size))
    F = np.where(sign > 0, F, 1.0 - F)
    F = np.where(xs.ravel() <= -1.0, 0.0, np.where(xs.ravel() >= 1.0, 1.0, F))
    f = np.where(np.abs(xs.ravel()) >= 1.0, 0.0, f)
    return F.reshape(xs.shape), f.reshape(xs.shape)


def diff_hdi(a1: float, b1: float, a2: float, b2: float, mass: float = 0.95) -> tuple[float, float]:
    """The exact `mass` HDI of X1 - X2, Xi ~ Beta(ai, bi) independent, all parameters >= 1."""
    lo, hi = diff_hdi_many(a1, b1, a2, b2, mass)
    return float(lo[0]), float(hi[0])


def diff_hdi_many(
    a1: ArrayLike, b1: ArrayLike, a2: ArrayLike, b2: ArrayLike, mass: float = 0.95
) -> tuple[Array, Array]:
    """`diff_hdi` elementwise over arrays of parameters (one vectorised Newton solve)."""
    p = _diff_params(a1, b1, a2, b2)
    check_mass(mass)
    diff, sign = _oriented(*p)
    mean, var, k3, k4 = _diff_moments(diff.ac, diff.bc, diff.ab, diff.bb)
    sd = np.sqrt(var)
    z = special.ndtri(0.5 * (1.0 + mass))
    # Start from the normal interval with its first-order Edgeworth corrections.
    shift = np.clip(k3 / var * (z * z - 3.0) / 6.0, -0.5 * sd, 0.5 * sd)
    widen = np.clip(k4 / (var * sd) * z * (z * z - 3.0) / 24.0, -0.5 * sd, 0.5 * sd)
    blo, bhi = diff.bounds
    l0 = np.clip(mean + shift - z * sd - widen, 0.9 * blo + 0.1 * mean, mean)
    u0 = np.clip(mean + shift + z * sd + widen, mean, 0.9 * bhi + 0.1 * mean)
    lo, hi, ok = solve_hdi(diff.evaluate, l0, u0, diff.bounds, mass)
    for j in np.flatnonzero(~ok):
        idx = np.array([j])

        def cdf(x: float, idx: NDArray[np.intp] = idx) -> float:
            return float(diff.evaluate(np.array([x]), idx)[0][0])

        def logpdf(x: float, idx: NDArray[np.intp] = idx) -> float:
            with np.errstate(divide="ignore"):
                return float(np.log(diff.evaluate(np.array([x]), idx)[1][0]))

        lo[j], hi[j] = bracket_hdi(cdf, logpdf, float(blo[j]), float(bhi[j]), mass)
    return np.where(sign > 0, lo, -hi), np.where(sign > 0, hi, -lo)


# --------------------------------------------------------------------------- fast path


def _diff_moments(a1: Array, b1: Array, a2: Array, b2: Array) -> tuple[Array, Array, Array, Array]:
    m1, v1, k31, k41 = beta_moments(a1, b1)
    m2, v2, k32, k42 = beta_moments(a2, b2)
    return m1 - m2, v1 + v2, k31 - k32, k41 + k42


def normal_diff_hdi(
    a1: ArrayLike, b1: ArrayLike, a2: ArrayLike, b2: ArrayLike, mass: float = 0.95
) -> tuple[Array, Array, Array]:
    """Normal approximation of the HDI of X1 - X2, with a bound on each endpoint's error.

    A measured bound, not a proven one. The error of the normal endpoints, in standard
    deviations of X1 - X2, is about 0.14 |skewness| + 0.07 |excess kurtosis| to first
    order (Edgeworth expansion at z = 1.96), plus second-order terms in the skewness of
    each Beta even where the two cancel. The error shape below, 0.25 |skew(D)| + 0.3 rho^2
    + 0.15 kappa (rho and kappa the summed absolute standardised third and fourth
    cumulants of X1 and X2), bounded the measured error of 15,000 random posteriors with
    a, b in [2, 1e5] at mass 0.95 with 16% to spare at the worst case. The terms of the
    expansion grow with z (as z^2 - 3, z (z^2 - 3), 2 z^3 - 5 z), so the shape is scaled
    by max(1, (z / 1.96)^3): on 3,000 random posteriors (three seeds) at masses from
    0.001 to 0.999999 the scaled shape needs a factor of at most 2.07 (at the smallest
    masses; 1.85 at 0.9999), and `NORMAL_BOUND_SAFETY` gives it 4. The fast path stops
    at 0.9999 (FAST_PATH_MASSES): beyond, the exact solver itself is not checked for
    non-integer parameters, so callers go exact there.
    tests/test_bayes.py checks the bound on fresh random posteriors at 0.9, 0.95, 0.99,
    0.999 and 0.9999. Where a threshold lies within the bound of an endpoint, use
    `diff_hdi_many` instead.
    """
    p = _diff_params(a1, b1, a2, b2)
    check_mass(mass)
    _, v1, k31, k41 = beta_moments(p[0], p[1])
    _, v2, k32, k42 = beta_moments(p[2], p[3])
    mean = p[0] / (p[0] + p[1]) - p[2] / (p[2] + p[3])
    var = v1 + v2
    sd = np.sqrt(var)
    z = special.ndtri(0.5 * (1.0 + mass))
    skew = np.abs(k31 - k32) / (var * sd)
    rho = (np.abs(k31) + np.abs(k32)) / (var * sd)
    kappa = (np.abs(k41) + np.abs(k42)) / (var * var)
    shape = 0.25 * skew + 0.3 * rho * rho + 0.15 * kappa
    shape *= max(1.0, (z / Z_FITTED) ** 3)
    bound = NORMAL_BOUND_SAFETY * shape * sd + 1e-12
    return mean - z * sd, mean + z * sd, bound
