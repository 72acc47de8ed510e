"""Beta posteriors, their summary, and the exact highest-density interval of one Beta.

A formation's success probability has the posterior Beta(a + k, b + n - k). The HDI
[l, u] is the root of  F(u) - F(l) = mass,  log f(l) = log f(u), found by Newton's method
with a bracketing fallback (`solve_hdi`, shared with `difference` for X1 - X2). With
a, b >= 1 every Beta is log-concave: the HDI is one interval and the root is unique.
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
from cornerfarm.common.stats.bounds import check_open_unit
from cornerfarm.common.stats.policy import DEFAULT_MASS, DEFAULT_PRIOR

GL_NODES = 48
"""Gauss-Legendre nodes per quadrature of the difference of two Betas: endpoint errors
~1e-11 for whole-number a, b in [1, 1e5] (the paper rule allows whole-number priors only:
with a non-integer a below about 4 the density's x^(a - 1) edge costs up to 5e-4 of mass)."""
TAIL = 1e-15
"""Probability left out in each tail of the integration variable."""
NEWTON_TOL = 1e-10
"""A Newton step smaller than this on both endpoints ends the iteration (the error left
is then of the order of its square)."""
NEWTON_MAX_ITER = 60

_GL_T, _GL_W = np.polynomial.legendre.leggauss(GL_NODES)

Array = NDArray[np.float64]


# --------------------------------------------------------------------------- checks


def check_shape(**params: Any) -> None:
    for name, value in params.items():
        if type(value) in (int, float):  # the common scalar case, without numpy's overhead
            if not (math.isfinite(value) and value > 0):
                raise InvalidInputError(f"{name} must be a positive finite number, got {value!r}")
            continue
        arr = np.asarray(value, dtype=float)
        if not (np.all(np.isfinite(arr)) and np.all(arr > 0)):
            raise InvalidInputError(f"{name} must be a positive finite number, got {value!r}")


def check_mass(mass: float) -> None:
    check_open_unit("mass", mass)


# --------------------------------------------------------------------------- posterior


def mean_variance(a: ArrayLike, b: ArrayLike) -> tuple[Array, Array]:
    """Mean and variance of Beta(a, b), elementwise: the one place they are written."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    s = a + b
    return a / s, a * b / (s * s * (s + 1.0))


@dataclass(frozen=True)
class BetaPosterior:
    """One formation's posterior: Beta(prior_a + k, prior_b + n - k) from a prior and
    integer counts, so that updates are exact and their order does not matter; with its
    games and HDI mass, it is what every view shows (the planner, the progress topics,
    the table, the plots)."""

    prior_a: float = DEFAULT_PRIOR[0]
    prior_b: float = DEFAULT_PRIOR[1]
    n: int = 0
    k: int = 0
    games: int = 0
    mass: float = DEFAULT_MASS
    """Of the HDI."""

    def __post_init__(self) -> None:
        check_shape(prior_a=self.prior_a, prior_b=self.prior_b)
        _check_counts(self.n, self.k)

    @classmethod
    def of(
        cls, prior: tuple[float, float], games: int, n: int, k: int, mass: float = DEFAULT_MASS
    ) -> BetaPosterior:
        return cls(prior[0], prior[1], n, k, games, mass)

    def update(self, n: int, k: int) -> BetaPosterior:
        """The posterior after one more game of `n` corner kicks with `k` successes."""
        _check_counts(n, k)
        return BetaPosterior(
            self.prior_a, self.prior_b, self.n + n, self.k + k, self.games + 1, self.mass
        )

    @property
    def a(self) -> float:
        return self.prior_a + self.k

    @property
    def b(self) -> float:
        return self.prior_b + self.n - self.k

    @property
    def mean(self) -> float:
        return float(mean_variance(self.a, self.b)[0])

    @property
    def variance(self) -> float:
        return float(mean_variance(self.a, self.b)[1])

    @functools.cached_property
    def hdi(self) -> tuple[float, float]:
        """The exact `mass` HDI, solved only when someone reads it (the planner does not)."""
        return beta_hdi(self.a, self.b, self.mass)

    def to_json(self) -> dict[str, object]:
        return {
            "games": self.games,
            "n": self.n,
            "k": self.k,
            "mean": self.mean,
            "hdi": list(self.hdi),
            "alpha": self.a,
            "beta": self.b,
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
    mean, var = mean_variance(a, b)
    skew = 2.0 * (b - a) * np.sqrt(s + 1.0) / ((s + 2.0) * np.sqrt(a * b))
    exkurt = 6.0 * ((a - b) ** 2 * (s + 1.0) - a * b * (s + 2.0)) / (a * b * (s + 2.0) * (s + 3.0))
    return mean, var, skew * var**1.5, exkurt * var * var


# --------------------------------------------------------------------------- Newton on the HDI
# Shared with `difference`: the solver works on any log-concave density given its
# distribution function, density and slope.


def beta_logpdf(x: Array, a: Array, b: Array, lbeta: Array | None = None) -> Array:
    if lbeta is None:
        lbeta = special.betaln(a, b)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = special.xlogy(a - 1.0, x) + special.xlog1py(b - 1.0, -x) - lbeta
    return np.where((x >= 0.0) & (x <= 1.0), out, -np.inf)


def solve_hdi(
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


def bracket_hdi(cdf: Any, logpdf: Any, lo: float, hi: float, mass: float) -> tuple[float, float]:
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
    check_shape(a=a, b=b)
    check_mass(mass)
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
            return special.betainc(aa, bb, x), np.exp(beta_logpdf(x, aa, bb)), g

        l0 = special.betaincinv(ai, bi, tail)
        u0 = special.betainccinv(ai, bi, tail)
        bounds = (np.zeros_like(ai), np.ones_like(ai))
        li, ui, ok = solve_hdi(evaluate, l0, u0, bounds, mass)
        for j in np.flatnonzero(~ok):
            aj, bj = float(ai[j]), float(bi[j])
            li[j], ui[j] = bracket_hdi(
                lambda x, aj=aj, bj=bj: float(special.betainc(aj, bj, x)),
                lambda x, aj=aj, bj=bj: float(beta_logpdf(np.array(x), aj, bj)),
                0.0,
                1.0,
                mass,
            )
        lo[inner], hi[inner] = li, ui
    return lo, hi


def is_log_concave(a: float, b: float) -> bool:
    """Whether Beta(a, b) is log-concave (a, b >= 1): its differences have one HDI interval."""
    return a >= 1.0 and b >= 1.0 and math.isfinite(a) and math.isfinite(b)
