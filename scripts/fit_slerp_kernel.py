#!/usr/bin/env python3
"""Prints the polynomial coefficients of include/presentpostures/detail/slerp_kernel.hpp.

Near-minimax (Chebyshev) fits with mpmath.chebyfit at 40 digits, highest degree first:
  sinc(x) = sin(x)/x as a polynomial in u = x^2 on [0, (pi/2)^2]
  atan(tau)/tau       as a polynomial in z = tau^2 on [0, tan(pi/8)^2]
Both are fitted as 1 + u * P(u) (P fitted to (f - 1) / u), so the constant
term is exactly 1 and identical quaternions interpolate to themselves exactly.
Usage: python3 scripts/fit_slerp_kernel.py   (needs python3-mpmath)
"""
import mpmath as mp

mp.mp.dps = 40


def sinc_of_u(u):
    return mp.mpf(-1) / 6 if u == 0 else (mp.sin(mp.sqrt(u)) / mp.sqrt(u) - 1) / u


def atan_ratio_of_z(z):
    return mp.mpf(-1) / 3 if z == 0 else (mp.atan(mp.sqrt(z)) / mp.sqrt(z) - 1) / z


FITS = [
    ("sinc, double", sinc_of_u, (mp.pi / 2) ** 2, 8, "%.17g"),
    ("sinc, float", sinc_of_u, (mp.pi / 2) ** 2, 5, "%.9gf"),
    ("atan ratio, double", atan_ratio_of_z, mp.tan(mp.pi / 8) ** 2, 11, "%.17g"),
    ("atan ratio, float", atan_ratio_of_z, mp.tan(mp.pi / 8) ** 2, 5, "%.9gf"),
]

for name, function, end, terms, fmt in FITS:
    coefficients, error = mp.chebyfit(function, [0, end], terms - 1, error=True)
    print("%s (%d terms, max error %s):" % (name, terms, mp.nstr(error * end, 3)))
    print("  " + ", ".join(fmt % float(c) for c in coefficients + [1]))
