"""An independent high-precision reference for Beta HDIs, in mpmath (tests only).

Nothing here shares code with cornerfarm.common.stats.beta: the incomplete Beta function is
Lentz's continued fraction in 20-digit arithmetic, integrals are mpmath quadratures.
`refine_beta` and `refine_diff` take a candidate HDI, evaluate both defining conditions
(equal density at the endpoints, the mass between them) to high precision and return the
endpoints after one Newton step, exact to far below 1e-9 from a candidate within 1e-6.
"""

from __future__ import annotations

import mpmath as mp

mp.mp.dps = 20
METHOD = "gauss-legendre"


def betainc(a: float, b: float, x: mp.mpf) -> mp.mpf:
    """Regularised incomplete Beta function I_x(a, b), by continued fraction."""
    a, b, x = mp.mpf(a), mp.mpf(b), mp.mpf(x)
    if x <= 0:
        return mp.mpf(0)
    if x >= 1:
        return mp.mpf(1)
    if x > (a + 1) / (a + b + 2):
        return 1 - betainc(b, a, 1 - x)
    front = mp.exp(a * mp.log(x) + b * mp.log1p(-x) - _lbeta(a, b)) / a
    tiny, eps = mp.mpf(10) ** -60, mp.mpf(10) ** -(mp.mp.dps - 2)
    f, c, d = mp.mpf(1), mp.mpf(1), mp.mpf(0)
    for i in range(100000):
        m = i // 2
        if i == 0:
            num = mp.mpf(1)
        elif i % 2 == 0:
            num = (m * (b - m) * x) / ((a + 2 * m - 1) * (a + 2 * m))
        else:
            num = -((a + m) * (a + b + m) * x) / ((a + 2 * m) * (a + 2 * m + 1))
        d = 1 + num * d
        d = 1 / (d if abs(d) > tiny else tiny)
        c = 1 + num / c
        c = c if abs(c) > tiny else tiny
        f *= c * d
        if abs(1 - c * d) < eps:
            break
    return front * (f - 1)


def _lbeta(a: mp.mpf, b: mp.mpf) -> mp.mpf:
    return mp.loggamma(a) + mp.loggamma(b) - mp.loggamma(a + b)


def logpdf(x: mp.mpf, a: float, b: float) -> mp.mpf:
    a, b = mp.mpf(a), mp.mpf(b)
    return (a - 1) * mp.log(x) + (b - 1) * mp.log1p(-x) - _lbeta(a, b)


def _spread(a: float, b: float) -> tuple[mp.mpf, mp.mpf]:
    a, b = mp.mpf(a), mp.mpf(b)
    return a / (a + b), mp.sqrt(a * b / ((a + b) ** 2 * (a + b + 1)))


def _points(a: float, b: float, extra: tuple = ()) -> list[mp.mpf]:
    m, s = _spread(a, b)
    raw = [m + j * s for j in (-16, -4, -1.5, 0, 1.5, 4, 16)]
    lo, hi = max(raw[0], mp.mpf(0)), min(raw[-1], mp.mpf(1))
    inner = [p for p in [*raw, *extra] if lo < p < hi]
    return sorted({lo, hi, *inner})


def _orient(a1: float, b1: float, a2: float, b2: float) -> tuple[tuple, tuple, int]:
    if _spread(a2, b2)[1] < _spread(a1, b1)[1]:
        return (a2, b2), (a1, b1), -1
    return (a1, b1), (a2, b2), 1


def beta_conditions(a: float, b: float, lo: float, hi: float) -> tuple[mp.mpf, mp.mpf]:
    """(mass between lo and hi, log-density ratio at the endpoints) of Beta(a, b)."""
    mass = betainc(a, b, hi) - betainc(a, b, lo)
    return mass, logpdf(mp.mpf(lo), a, b) - logpdf(mp.mpf(hi), a, b)


def refine_beta(a: float, b: float, lo: float, hi: float, mass: float) -> tuple[float, float]:
    lo_, hi_ = mp.mpf(lo), mp.mpf(hi)
    e1, e2 = beta_conditions(a, b, lo, hi)
    e1 -= mass
    fl, fu = mp.exp(logpdf(lo_, a, b)), mp.exp(logpdf(hi_, a, b))
    gl = (a - 1) / lo_ - (b - 1) / (1 - lo_)
    gu = (a - 1) / hi_ - (b - 1) / (1 - hi_)
    return _newton(lo_, hi_, e1, e2, fl, fu, gl, gu)


def diff_pdf(d: float, a1: float, b1: float, a2: float, b2: float) -> mp.mpf:
    """Density of X1 - X2 at d: the integral of f_C(x) f_B(x - d) over C's bulk."""
    (ac, bc), (ab, bb), sign = _orient(a1, b1, a2, b2)
    d = sign * mp.mpf(d)
    lo, hi = max(mp.mpf(0), d), min(mp.mpf(1), 1 + d)
    pts = [p for p in _points(ac, bc, (lo, hi)) if lo <= p <= hi]
    if len(pts) < 2:
        return mp.mpf(0)
    value = mp.quad(lambda x: mp.exp(logpdf(x, ac, bc) + logpdf(x - d, ab, bb)), pts, method=METHOD)
    return mp.re(value)


def diff_mass(lo: float, hi: float, a1: float, b1: float, a2: float, b2: float) -> mp.mpf:
    """P(lo <= X1 - X2 <= hi) = E_C[F_B(C - lo) - F_B(C - hi)] (oriented)."""
    (ac, bc), (ab, bb), sign = _orient(a1, b1, a2, b2)
    lo_, hi_ = (mp.mpf(lo), mp.mpf(hi)) if sign > 0 else (-mp.mpf(hi), -mp.mpf(lo))

    def integrand(x: mp.mpf) -> mp.mpf:
        return mp.exp(logpdf(x, ac, bc)) * (betainc(ab, bb, x - lo_) - betainc(ab, bb, x - hi_))

    kinks = (lo_, hi_, lo_ + 1, hi_ + 1)
    return mp.re(mp.quad(integrand, _points(ac, bc, kinks), method=METHOD))


def diff_conditions(
    a1: float, b1: float, a2: float, b2: float, lo: float, hi: float
) -> tuple[mp.mpf, mp.mpf]:
    mass = diff_mass(lo, hi, a1, b1, a2, b2)
    return mass, mp.log(diff_pdf(lo, a1, b1, a2, b2)) - mp.log(diff_pdf(hi, a1, b1, a2, b2))


def refine_diff(
    a1: float, b1: float, a2: float, b2: float, lo: float, hi: float, mass: float
) -> tuple[float, float, float, float]:
    """(refined lo, refined hi, mass between lo and hi, log density ratio at lo and hi)."""
    lo_, hi_ = mp.mpf(lo), mp.mpf(hi)
    got_mass, e2 = diff_conditions(a1, b1, a2, b2, lo, hi)
    e1 = got_mass - mass
    h = mp.mpf(10) ** -7

    def slope(x: mp.mpf) -> mp.mpf:
        up, down = diff_pdf(x + h, a1, b1, a2, b2), diff_pdf(x - h, a1, b1, a2, b2)
        return (mp.log(up) - mp.log(down)) / (2 * h)

    fl, fu = diff_pdf(lo_, a1, b1, a2, b2), diff_pdf(hi_, a1, b1, a2, b2)
    new_lo, new_hi = _newton(lo_, hi_, e1, e2, fl, fu, slope(lo_), slope(hi_))
    return new_lo, new_hi, float(got_mass), float(e2)


def _newton(lo, hi, e1, e2, fl, fu, gl, gu) -> tuple[float, float]:
    det = fl * gu - fu * gl
    return float(mp.re(lo + (e1 * gu + fu * e2) / det)), float(
        mp.re(hi + (fl * e2 + gl * e1) / det)
    )
