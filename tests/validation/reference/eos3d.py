"""Reference equation of state of the hard-sphere fluid, Z(nu) = P V / (N k T), nu = N pi d^3 / (6 V).

Accurate reference: Kolafa, Labik & Malijevsky (KLM)
------------------------------------------------------
J. Kolafa, S. Labik and A. Malijevsky, "Accurate equation of state of the hard sphere fluid in stable
and metastable regions", Phys. Chem. Chem. Phys. 6 (2004) 2335-2340. Their MD compressibility factors
(relative error < 4e-5 at the 95 % level, reduced densities 0.20-1.03, extrapolated to N -> infinity)
are fitted by a power series in x = nu / (1 - nu) that reproduces the virial coefficients B2-B6::

    Z_KLM = 1 + 4 x + 6 x^2 + 2.36476838 x^3 - 0.869855149 x^4 + 1.1062803 x^5 - 1.09504933 x^6
              + 0.637614043 x^7 - 0.227939731 x^10 + 0.109894767 x^14 - 0.00906797261 x^22

These coefficients are the authors' own, as distributed with the paper's supplementary data
(hsmd.zip, file hseos.c, function zB6_11348); the printed paper was not available to this project,
so the equality with its printed equation is not checked here. Two independent checks are tests
(tests/validation/test_reference_ed_3d.py): the series reproduces the authors' tabulated MD point
Z = 3.2693735 +- 0.0000236 at reduced density rho d^3 = 0.50 (nu = 0.26179939, file zfinal.res) to
1.2e-5; its Taylor series in nu reproduces B2-B6 of Clisby & McCoy (below), as the fit was built to; and
it agrees with the Pade-resummed ten-term virial series below to < 3e-6 for nu <= 0.3 (1.1e-4 at 0.4,
5e-4 at 0.45, 8e-4 at 0.5, where the ten known coefficients no longer suffice).

Second reference: Pade-resummed virial series
---------------------------------------------
``Z = 1 + sum_{n>=2} b_n nu^(n-1)`` with ``b_n = 4^(n-1) B_n / B_2^(n-1)`` (B_2 rho = 4 nu in 3D),
B_n / B_2^(n-1) for n = 3..10 from N. Clisby and B. M. McCoy, J. Stat. Phys. 122 (2006) 15-57,
Table 1, column D = 3 (B3 = 5/8 and B4 exact); resummed as for disks (tests/validation/reference/eos.py):
median of the [5/4], [4/5], [6/3], [3/6], [7/2] Pade approximants.

Approximate reference: Carnahan-Starling
----------------------------------------
N. F. Carnahan and K. E. Starling, J. Chem. Phys. 51 (1969) 635:
``Z_CS = (1 + nu + nu^2 - nu^3) / (1 - nu)^3 = 1 + 4 nu g_CS`` with ``g_CS = (1 - nu/2) / (1 - nu)^3``.
Relative to KLM: -0.025 % (nu = 0.1), -0.13 % (0.2), -0.20 % (0.25), -0.26 % (0.3), -0.28 % (0.4),
-0.21 % (0.45), -0.13 % (0.5)
(``python tests/validation/reference/eos3d.py`` prints the table).

Contact value and collision rate
--------------------------------
Virial theorem for hard spheres: ``Z = 1 + (2 pi / 3) n d^3 g(d) = 1 + 4 nu g(d)`` (e.g. Hansen &
McDonald, Theory of Simple Liquids, Eq. (2.5.25) with a hard-core potential), so ``g_true = (Z - 1) /
(4 nu)``. The equilibrium collision rate per particle is ``omega = n g(d) d^2 pi <|v_12|>`` (flux of
partners through the contact sphere of area 4 pi d^2, half of them approaching, times g) with the mean
relative speed ``<|v_12|> = sqrt(16 T / (pi m))``, i.e. ``omega = 4 n d^2 g sqrt(pi T / m)``
(Chapman & Cowling; Enskog) ``= 24 nu g vbar / (sqrt(pi) d)``, ``vbar = sqrt(T/m)``. This is exact in
elastic equilibrium with the true g (molecular chaos at contact holds for hard spheres in
equilibrium). Hence Z follows from the measured rate: ``Z = 1 + omega sqrt(pi) d / (6 vbar)``.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.interpolate import pade

#: Z_KLM = 1 + sum_k c_k x^k, x = nu/(1 - nu): (power, coefficient) (Kolafa, Labik, Malijevsky 2004).
KLM_TERMS = (
    (1, 4.0),
    (2, 6.0),
    (3, 2.36476838),
    (4, -0.869855149),
    (5, 1.1062803),
    (6, -1.09504933),
    (7, 0.637614043),
    (10, -0.227939731),
    (14, 0.109894767),
    (22, -0.00906797261),
)

#: The authors' MD point used to check the series: (reduced density rho d^3, Z, its standard deviation).
KLM_MD_POINT = (0.50, 3.2693735, 0.0000236)

#: B_n / B_2^(n-1) for hard spheres, n = 3..10 (Clisby & McCoy 2006, Table 1, D = 3).
B_RATIO_3D = (0.625, 0.2869495, 0.110252, 0.03888198, 0.01302354, 0.0041832, 0.0013094, 0.0004035)

#: Z = sum_k COEFFS_3D[k] nu^k (COEFFS_3D[0] = 1, [1] = 4).
COEFFS_3D = np.array([1.0, 4.0] + [x * 4.0 ** (n - 1) for n, x in zip(range(3, 11), B_RATIO_3D)])

_ORDERS = ((5, 4), (4, 5), (6, 3), (3, 6), (7, 2))
_APPROXIMANTS = tuple(pade(COEFFS_3D, m, l) for l, m in _ORDERS)

#: Largest packing fraction at which the fluid references are used (freezing is at 0.494).
NU_MAX = 0.55


def _check(nu, name):
    nu = np.asarray(nu, dtype=float)
    if np.any((nu < 0) | (nu > NU_MAX)):
        raise ValueError(f"{name}: nu = {nu} outside the hard-sphere fluid range 0 <= nu <= {NU_MAX}")
    return nu


def z_klm(nu):
    """Hard-sphere compressibility factor of Kolafa, Labik & Malijevsky (2004) (see module docstring)."""
    nu = _check(nu, "z_klm")
    x = nu / (1.0 - nu)
    return 1.0 + sum(c * x**k for k, c in KLM_TERMS)


def z_carnahan_starling(nu):
    """Carnahan-Starling ``(1 + nu + nu^2 - nu^3) / (1 - nu)^3``."""
    nu = _check(nu, "z_carnahan_starling")
    return (1.0 + nu + nu * nu - nu**3) / (1.0 - nu) ** 3


def z_virial_pade(nu):
    """Median of five order-9 Pade resummations of the ten-term hard-sphere virial series."""
    nu = _check(nu, "z_virial_pade")
    return np.median(np.array([p(nu) / q(nu) for p, q in _APPROXIMANTS]), axis=0)


def z_reference(nu):
    """The reference used by the 3D validation tests: Kolafa-Labik-Malijevsky."""
    return z_klm(nu)


def contact_value_reference(nu):
    """Contact value of g(r) from the reference EOS, ``g = (Z - 1) / (4 nu)``."""
    nu = np.asarray(nu, dtype=float)
    return (z_reference(nu) - 1.0) / (4.0 * nu)


def collision_rate_reference(nu, vbar, d):
    """Equilibrium collision rate per particle (s^-1), ``24 nu g_true vbar / (sqrt(pi) d)``."""
    return 24.0 * nu * contact_value_reference(nu) * vbar / (math.sqrt(math.pi) * d)


def z_from_collision_rate(rate, vbar, d):
    """Z from the measured rate per particle: ``1 + rate sqrt(pi) d / (6 vbar)`` (inverse of the above)."""
    return 1.0 + rate * math.sqrt(math.pi) * d / (6.0 * vbar)


def table(nus=(0.1, 0.2, 0.25, 0.3, 0.4, 0.45, 0.5)) -> str:
    """Text table of KLM against Pade-virial and Carnahan-Starling (for docs/validation.md)."""
    lines = ["nu     Z_KLM      Z_Pade     Pade/KLM-1   Z_CS       CS/KLM-1   g_true   g_CS"]
    for nu in nus:
        z = float(z_klm(nu))
        zp = float(z_virial_pade(nu))
        zc = float(z_carnahan_starling(nu))
        gcs = (1 - nu / 2) / (1 - nu) ** 3
        lines.append(
            f"{nu:<5.2f}  {z:.6f}  {zp:.6f}  {100 * (zp / z - 1):+.4f} %   {zc:.6f}  "
            f"{100 * (zc / z - 1):+.3f} %   {float(contact_value_reference(nu)):.5f}  {gcs:.5f}"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    print(table())
