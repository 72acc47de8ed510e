"""Beta posteriors, and exact highest-density intervals of one Beta and of a difference.

A formation's success probability has the posterior Beta(a + k, b + n - k). Comparing two
formations needs the HDI of X1 - X2 with Xi ~ Beta(ai, bi) independent. Neither scipy nor
the usual Bayesian packages have it exactly (sample-based HDIs are ~1e-3 off, enough to
flip decisions near a threshold), so it is computed here:

- the density, distribution function and slope of X1 - X2 by Gauss-Legendre quadrature
  over the more concentrated of the two variables, restricted to where both densities
  are positive (so the integrand is smooth);
- the HDI [l, u] as the root of  F(u) - F(l) = mass,  log f(l) = log f(u)  by Newton's
  method started from the normal approximation, with a bracketing fallback. With a, b >= 1
  every Beta, and so every difference, is log-concave: the HDI is one interval and the
  root is unique.

The fast path, `normal_diff_hdi`, is the normal approximation with an error bound; callers
must use the exact interval wherever an endpoint is within that bound of a threshold.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import optimize, special

from cornerfarm.common.errors import InvalidInputError

GL_NODES = 48
"""Gauss-Legendre nodes per quadrature; endpoint errors ~1e-11 for a, b in [1, 1e5]."""
TAIL = 1e-15
"""Probability left out in each tail of the integration variable."""
NEWTON_TOL = 1e-10
"""A Newton step smaller than this on both endpoints ends the iteration (the error left
is then of the order of its square)."""
NEWTON_MAX_ITER = 60
NORMAL_BOUND_SAFETY = 4.0
"""Factor on the normal approximation's measured error shape (see `normal_diff_hdi`)."""

_GL_T, _GL_W = np.polynomial.legendre.leggauss(GL_NODES)

Array = NDArray[np.float64]


# --------------------------------------------------------------------------- checks


def _check_shape(**params: Any) -> None:
    for name, value in params.items():
        if type(value) in (int, float):  # the common scalar case, without numpy's overhead
            if not (math.isfinite(value) and value > 0):
                raise InvalidInputError(f"{name} must be a positive finite number, got {value!r}")
            continue
        arr = np.asarray(value, dtype=float)
        if not (np.all(np.isfinite(arr)) and np.all(arr > 0)):
            raise InvalidInputError(f"{name} must be a positive finite number, got {value!r}")


def _check_mass(mass: float) -> None:
    if not (isinstance(mass, int | float) and 0.0 < mass < 1.0):
        raise InvalidInputError(f"mass must be strictly between 0 and 1, got {mass!r}")


# --------------------------------------------------------------------------- posterior


@dataclass(frozen=True)
class BetaPosterior:
    """Beta(prior_a + k, prior_b + n - k): a prior and integer counts, so that updates are
    exact and their order does not matter."""

    prior_a: float = 2.0
    prior_b: float = 2.0
    n: int = 0
    k: int = 0

    def __post_init__(self) -> None:
        _check_shape(prior_a=self.prior_a, prior_b=self.prior_b)
        _check_counts(self.n, self.k)

    def update(self, n: int, k: int) -> BetaPosterior:
        """The posterior after one more game of `n` corner kicks with `k` successes."""
        _check_counts(n, k)
        return BetaPosterior(self.prior_a, self.prior_b, self.n + n, self.k + k)

    @property
    def a(self) -> float:
        return self.prior_a + self.k

    @property
    def b(self) -> float:
        return self.prior_b + self.n - self.k

    @property
    def mean(self) -> float:
        return self.a / (self.a + self.b)

    @property
    def variance(self) -> float:
        s = self.a + self.b
        return self.a * self.b / (s * s * (s + 1.0))

    def hdi(self, mass: float = 0.95) -> tuple[float, float]:
        return beta_hdi(self.a, self.b, mass)


@dataclass(frozen=True)
class PosteriorSummary:
    """What every view shows of one formation's posterior: the one summary that the
    planner, the engine's progress topics, the table and the plots read."""

    games: int
    n: int
    k: int
    alpha: float
    beta: float
    """The posterior is Beta(alpha, beta)."""
    mass: float
    """Of the HDI."""

    @classmethod
    def of(
        cls, prior: tuple[float, float], games: int, n: int, k: int, mass: float
    ) -> PosteriorSummary:
        return cls(games, n, k, prior[0] + k, prior[1] + n - k, mass)

    @property
    def mean(self) -> float:
        return self.alpha / (self.alpha + self.beta)

    @property
    def variance(self) -> float:
        s = self.alpha + self.beta
        return self.alpha * self.beta / (s * s * (s + 1.0))

    @functools.cached_property
    def hdi(self) -> tuple[float, float]:
        """The exact `mass` HDI, solved only when someone reads it (the planner does not)."""
        return beta_hdi(self.alpha, self.beta, self.mass)

    def to_json(self) -> dict[str, object]:
        return {
            "games": self.games,
            "n": self.n,
            "k": self.k,
            "mean": self.mean,
            "hdi": list(self.hdi),
            "alpha": self.alpha,
            "beta": self.beta,
        }


def _check_counts(n: int, k: int) -> None:
    if isinstance(n, bool) or isinstance(k, bool) or not isinstance(n, int | np.integer):
        raise InvalidInputError(f"n must be an integer count, got {n!r}")
    if not isinstance(k, int | np.integer):
        raise InvalidInputError(f"k must be an integer count, got {k!r}")
    if n < 0 or k < 0:
        raise InvalidInputError(f"counts must be non-negative, got n={n}, k={k}")
    if k > n:
        raise InvalidInputError(f"successes k={k} exceed corner kicks n={n}")


def beta_moments(a: ArrayLike, b: ArrayLike) -> tuple[Array, Array, Array, Array]:
    """Mean, variance, third and fourth cumulant of Beta(a, b), elementwise."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    s = a + b
    mean = a / s
    var = a * b / (s * s * (s + 1.0))
    skew = 2.0 * (b - a) * np.sqrt(s + 1.0) / ((s + 2.0) * np.sqrt(a * b))
    exkurt = 6.0 * ((a - b) ** 2 * (s + 1.0) - a * b * (s + 2.0)) / (a * b * (s + 2.0) * (s + 3.0))
    return mean, var, skew * var**1.5, exkurt * var * var


# --------------------------------------------------------------------------- Newton on the HDI


def _beta_logpdf(x: Array, a: Array, b: Array, lbeta: Array | None = None) -> Array:
    if lbeta is None:
        lbeta = special.betaln(a, b)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = special.xlogy(a - 1.0, x) + special.xlog1py(b - 1.0, -x) - lbeta
    return np.where((x >= 0.0) & (x <= 1.0), out, -np.inf)


def _solve_hdi(
    evaluate: Any, lo: Array, hi: Array, bounds: tuple[Array, Array], mass: float
) -> tuple[Array, Array, NDArray[np.bool_]]:
    """Newton on F(u) - F(l) = mass, log f(l) = log f(u); returns (l, u, converged).

    `evaluate(x, idx)` gives (F, f, dlogf) at x for the elements idx.
    """
    lo_, u = lo.astype(float).copy(), hi.astype(float).copy()
    blo, bhi = bounds
    active = np.arange(lo_.size)
    done = np.zeros(lo_.size, dtype=bool)
    for _ in range(NEWTON_MAX_ITER):
        if active.size == 0:
            break
        m = active.size
        F, f, g = evaluate(np.concatenate([lo_[active], u[active]]), np.concatenate([active] * 2))
        Fl, Fu, fl, fu, gl, gu = F[:m], F[m:], f[:m], f[m:], g[:m], g[m:]
        e1 = Fu - Fl - mass
        with np.errstate(divide="ignore", invalid="ignore"):
            e2 = np.log(fl) - np.log(fu)
            det = fl * gu - fu * gl
            dl = (e1 * gu + fu * e2) / det
            du = (fl * e2 + gl * e1) / det
        bad = ~(np.isfinite(dl) & np.isfinite(du))
        dl[bad], du[bad] = 0.0, 0.0
        la, ua = lo_[active], u[active]
        nl, nu = la + dl, ua + du
        # Stay inside the support and keep l < u: halve the way to any boundary crossed.
        nl = np.where(nl <= blo[active], 0.5 * (la + blo[active]), nl)
        nu = np.where(nu >= bhi[active], 0.5 * (ua + bhi[active]), nu)
        cross = nl >= nu
        nl = np.where(cross, la, nl)
        nu = np.where(cross, ua, nu)
        lo_[active], u[active] = nl, nu
        small = (np.abs(nl - la) < NEWTON_TOL) & (np.abs(nu - ua) < NEWTON_TOL) & ~bad & ~cross
        done[active[small]] = True
        active = active[~small & ~bad]
    return lo_, u, done


_RTOL = 4 * float(np.finfo(float).eps)
"""The smallest relative tolerance brentq accepts."""


def _bracket_hdi(cdf: Any, logpdf: Any, lo: float, hi: float, mass: float) -> tuple[float, float]:
    """The HDI of a unimodal density by nested bracketing: slow, but always converges."""

    def upper_for(l_: float) -> float:
        target = cdf(l_) + mass
        if cdf(hi) <= target:  # the interval reaches the end of the support
            return hi
        return optimize.brentq(lambda x: cdf(x) - target, l_, hi, xtol=1e-15, rtol=_RTOL)

    def finite(v: float) -> float:
        return max(v, -1e300)

    l_max = optimize.brentq(lambda x: cdf(x) - (1.0 - mass), lo, hi, xtol=1e-15, rtol=_RTOL)
    l_min = lo
    if l_max <= l_min:
        return l_min, upper_for(l_min)
    h = lambda x: finite(logpdf(x)) - finite(logpdf(upper_for(x)))  # noqa: E731
    if h(l_min) >= 0.0:
        return l_min, upper_for(l_min)
    root = optimize.brentq(h, l_min, l_max, xtol=1e-15, rtol=_RTOL)
    return root, upper_for(root)


# --------------------------------------------------------------------------- one Beta


def beta_hdi(a: float, b: float, mass: float = 0.95) -> tuple[float, float]:
    """The `mass` highest-density interval of Beta(a, b).

    Monotone densities (a <= 1 <= b or b <= 1 <= a) have the interval at the edge; a
    U-shaped Beta (a < 1 and b < 1) has no single HDI interval and is refused.
    Cached: the coordinator asks again for every formation whose counts did not move.
    """
    return _beta_hdi_cached(float(a), float(b), float(mass))


@functools.lru_cache(maxsize=4096)
def _beta_hdi_cached(a: float, b: float, mass: float) -> tuple[float, float]:
    lo, hi = beta_hdi_many(np.array([a], dtype=float), np.array([b], dtype=float), mass)
    return float(lo[0]), float(hi[0])


def beta_hdi_many(a: ArrayLike, b: ArrayLike, mass: float = 0.95) -> tuple[Array, Array]:
    """`beta_hdi` elementwise over arrays of parameters."""
    a, b = np.broadcast_arrays(np.asarray(a, dtype=float), np.asarray(b, dtype=float))
    a, b = a.ravel().copy(), b.ravel().copy()
    _check_shape(a=a, b=b)
    _check_mass(mass)
    if np.any((a < 1.0) & (b < 1.0)):
        raise InvalidInputError(
            "Beta(a, b) with a < 1 and b < 1 is U-shaped and has no single HDI interval; "
            f"got a={a[(a < 1) & (b < 1)][0]!r}, b={b[(a < 1) & (b < 1)][0]!r}"
        )
    lo = np.empty_like(a)
    hi = np.empty_like(a)
    left = (a <= 1.0) & (b >= 1.0) & ~((a == 1.0) & (b == 1.0))
    right = (b <= 1.0) & (a >= 1.0) & ~((a == 1.0) & (b == 1.0))
    flat = (a == 1.0) & (b == 1.0)
    lo[left], hi[left] = 0.0, special.betaincinv(a[left], b[left], mass)
    lo[right], hi[right] = special.betainccinv(a[right], b[right], mass), 1.0
    lo[flat], hi[flat] = 0.5 * (1.0 - mass), 0.5 * (1.0 + mass)
    inner = ~(left | right | flat)
    if np.any(inner):
        ai, bi = a[inner], b[inner]
        tail = 0.5 * (1.0 - mass)

        def evaluate(x: Array, idx: NDArray[np.intp]) -> tuple[Array, Array, Array]:
            aa, bb = ai[idx], bi[idx]
            with np.errstate(divide="ignore", invalid="ignore"):
                g = (aa - 1.0) / x - (bb - 1.0) / (1.0 - x)
            return special.betainc(aa, bb, x), np.exp(_beta_logpdf(x, aa, bb)), g

        l0 = special.betaincinv(ai, bi, tail)
        u0 = special.betainccinv(ai, bi, tail)
        bounds = (np.zeros_like(ai), np.ones_like(ai))
        li, ui, ok = _solve_hdi(evaluate, l0, u0, bounds, mass)
        for j in np.flatnonzero(~ok):
            aj, bj = float(ai[j]), float(bi[j])
            li[j], ui[j] = _bracket_hdi(
                lambda x, aj=aj, bj=bj: float(special.betainc(aj, bj, x)),
                lambda x, aj=aj, bj=bj: float(_beta_logpdf(np.array(x), aj, bj)),
                0.0,
                1.0,
                mass,
            )
        lo[inner], hi[inner] = li, ui
    return lo, hi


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
        self.fb0 = np.exp(_beta_logpdf(np.zeros_like(ab), ab, bb))
        self.fb1 = np.exp(_beta_logpdf(np.ones_like(ab), ab, bb))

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
        fc = np.exp(_beta_logpdf(x, ac, bc, lbc))
        fb = np.exp(_beta_logpdf(y, ab, bb, lbb))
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
        slope -= np.where(lower_moves, np.exp(_beta_logpdf(d, acf, bcf)) * self.fb0[idx], 0.0)
        slope += np.where(upper_moves, np.exp(_beta_logpdf(d + 1.0, acf, bcf)) * self.fb1[idx], 0.0)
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
    _check_shape(a1=out[0], b1=out[1], a2=out[2], b2=out[3])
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
    _check_mass(mass)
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
    lo, hi, ok = _solve_hdi(diff.evaluate, l0, u0, diff.bounds, mass)
    for j in np.flatnonzero(~ok):
        idx = np.array([j])

        def cdf(x: float, idx: NDArray[np.intp] = idx) -> float:
            return float(diff.evaluate(np.array([x]), idx)[0][0])

        def logpdf(x: float, idx: NDArray[np.intp] = idx) -> float:
            with np.errstate(divide="ignore"):
                return float(np.log(diff.evaluate(np.array([x]), idx)[1][0]))

        lo[j], hi[j] = _bracket_hdi(cdf, logpdf, float(blo[j]), float(bhi[j]), mass)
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

    The error of the normal endpoints, in standard deviations of X1 - X2, is about
    0.14 |skewness| + 0.07 |excess kurtosis| to first order (Edgeworth expansion at
    z = 1.96), plus second-order terms in the skewness of each Beta even where the two
    cancel. The error shape below, 0.25 |skew(D)| + 0.3 rho^2 + 0.15 kappa (rho and kappa
    the summed absolute standardised third and fourth cumulants of X1 and X2), bounded
    the measured error of 15,000 random posteriors with a, b in [2, 1e5] with 16% to
    spare at the worst case; `NORMAL_BOUND_SAFETY` multiplies it again. tests/test_bayes.py
    checks the bound on fresh random posteriors. Where a threshold lies within the bound
    of an endpoint, use `diff_hdi_many` instead.
    """
    p = _diff_params(a1, b1, a2, b2)
    _check_mass(mass)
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
    bound = NORMAL_BOUND_SAFETY * shape * sd + 1e-12
    return mean - z * sd, mean + z * sd, bound


def is_log_concave(a: float, b: float) -> bool:
    """Whether Beta(a, b) is log-concave (a, b >= 1): its differences have one HDI interval."""
    return a >= 1.0 and b >= 1.0 and math.isfinite(a) and math.isfinite(b)
