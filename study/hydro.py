"""Linear hydrodynamics of the homogeneous cooling state (HCS) of inelastic hard disks: the shear
instability.

In the HCS the transverse (shear) part of a Fourier mode of the flow velocity, u_T(k, t), obeys the
linearised Navier-Stokes equation ``rho d u_T / dt = -eta k^2 u_T`` (no coupling to density or
temperature in linear order), while the temperature cools as ``dT/dt = -zeta T``. The energy of the
mode in units of the thermal (equipartition) share, ``rho |u_T|^2 / T``, therefore changes at the rate
``zeta - 2 eta k^2 / rho``: modes with ``k < k_c`` grow,

    k_c^2 = rho zeta / (2 eta),                                                       (1)

(Goldhirsch & Zanetti, Phys. Rev. Lett. 70 (1993) 1619; McNamara, Phys. Fluids A 5 (1993) 3056;
van Noije & Ernst, Granular Matter 1 (1998) 57, the shear mode of their linearised hydrodynamics,
there written as ``k_perp = 1/xi_perp``; Brey, Ruiz-Montero & Moreno, Phys. Rev. E 55 (1997) 2846).
Both zeta and eta are proportional to sqrt(T), so k_c does not change as the gas cools.

The coefficients used here (the quasi-elastic approximation of van Noije & Ernst: elastic transport
coefficients, dissipation only in the cooling rate):

* cooling rate of Haff's law as the paper writes it (Luding 2002, Eq. (3) with
  ``tau = (1 - r^2) t / (4 t_E)``): ``E = (1 + tau)^-2`` gives ``zeta = -d ln T / dt = (1 - r^2) /
  (2 t_E)``, ``t_E^-1 = 8 nu g(nu) sqrt(T/m) / (sqrt(pi) d)``, ``g(nu) = (1 - 7 nu/16)/(1 - nu)^2``
  (temperature ``T = K/N``, so ``vbar = sqrt(T/m)``);
* Enskog shear viscosity of hard disks (Gass, J. Chem. Phys. 54 (1971) 1898; the same form in
  Jenkins & Richman, Phys. Fluids 28 (1985) 3485, for disks):
  ``eta = eta_0 [1/g + 2 nu + (1 + 8/pi) nu^2 g]`` with the dilute (first Sonine) value
  ``eta_0 = (1 / (2 d)) sqrt(m T / pi)``;
* mass density ``rho = n m`` with ``n = 4 nu / (pi d^2)``.

Inserted in (1), m and T drop out:

    k_c d = 4 nu sqrt( (1 - r^2) g(nu) / (pi F(nu)) ),   F(nu) = 1/g + 2 nu + (1 + 8/pi) nu^2 g,   (2)

and the critical wavelength is ``lambda_c = 2 pi / k_c``. For nu = 0.25: k_c d = 0.254 (lambda_c =
24.7 d) at r = 0.9 and k_c d = 0.466 (lambda_c = 13.5 d) at r = 0.6. The dissipation dependence of
the transport coefficients (Garzo, Phys. Rev. E 72 (2005) 021106) is left out; it shifts k_c by a
few per cent at r = 0.9 and more at r = 0.6.

Hard spheres (``dimension=3``), the same approximations:

* cooling rate from the 3D Haff law (``tau = (1 - r^2) t / (6 t_E)``, solver/scene.py):
  ``zeta = (1 - r^2) / (3 t_E)``, ``t_E^-1 = 24 nu g(nu) sqrt(T/m) / (sqrt(pi) d)`` with the
  Carnahan-Starling ``g(nu) = (1 - nu/2)/(1 - nu)^3``;
* Enskog shear viscosity of hard spheres in the first Sonine approximation (Chapman & Cowling, The
  Mathematical Theory of Non-uniform Gases, 3rd ed. (1970), Sec. 16.41; the elastic limit of Garzo &
  Dufty, Phys. Rev. E 59 (1999) 5895): ``eta = eta_0 F3(nu)``,
  ``F3 = (1/g) (1 + 8 nu g / 5)^2 + 768 nu^2 g / (25 pi)``, ``eta_0 = (5 / (16 d^2)) sqrt(m T / pi)``;
* ``rho = n m``, ``n = 6 nu / (pi d^3)``.

Inserted in (1):

    k_c d = 8 nu sqrt( 6 (1 - r^2) g(nu) / (5 pi F3(nu)) ),                                     (3)

for nu = 0.25: k_c d = 0.457 (lambda_c = 13.7 d) at r = 0.9.
"""

from __future__ import annotations

import math

from solver.scene import contact_value

#: The highest packing fraction of each dimension accepted (close packing: disks 0.9069, spheres 0.7405).
_CLOSE_PACKING = {2: 0.9069, 3: 0.7405}


def _check(nu: float, r: float, dimension: int = 2) -> tuple[float, float]:
    try:
        nu, r = float(nu), float(r)
    except (TypeError, ValueError):
        raise ValueError(f"critical_wavenumber: nu = {nu!r}, r = {r!r} must be numbers") from None
    if dimension not in _CLOSE_PACKING:
        raise ValueError(f"critical_wavenumber: dimension = {dimension!r} is invalid: allowed 2 or 3")
    top = _CLOSE_PACKING[dimension]
    if not (math.isfinite(nu) and 0.0 < nu < top):
        raise ValueError(
            f"critical_wavenumber: packing fraction nu = {nu!r} is invalid: allowed 0 < nu < {top}"
        )
    if not (math.isfinite(r) and 0.0 <= r <= 1.0):
        raise ValueError(f"critical_wavenumber: restitution r = {r!r} is invalid: allowed 0 <= r <= 1")
    return nu, r


def enskog_viscosity_factor(nu: float) -> float:
    """``F(nu) = eta / eta_0 = 1/g + 2 nu + (1 + 8/pi) nu^2 g`` of hard disks (Gass 1971; module
    docstring), g the contact value of Luding 2002 (text below Eq. (3))."""
    nu, _ = _check(nu, 1.0)
    g = contact_value(nu)
    return 1.0 / g + 2.0 * nu + (1.0 + 8.0 / math.pi) * nu * nu * g


def enskog_viscosity_factor3(nu: float) -> float:
    """``F3(nu) = eta / eta_0 = (1/g) (1 + 8 nu g/5)^2 + 768 nu^2 g / (25 pi)`` of hard spheres (Enskog,
    first Sonine approximation; module docstring), g the Carnahan-Starling contact value."""
    nu, _ = _check(nu, 1.0, 3)
    g = contact_value(nu, 3)
    return (1.0 + 1.6 * nu * g) ** 2 / g + 768.0 * nu * nu * g / (25.0 * math.pi)


def critical_wavenumber(nu: float, r: float, dimension: int = 2) -> float:
    """Critical wavenumber of the HCS shear instability in units of 1/d, Eq. (2) of the module
    docstring: ``k_c d = 4 nu sqrt((1 - r^2) g / (pi F))``; shear modes with ``k < k_c`` grow
    (0 for r = 1: no instability). Spheres (``dimension=3``): Eq. (3),
    ``k_c d = 8 nu sqrt(6 (1 - r^2) g / (5 pi F3))``."""
    nu, r = _check(nu, r, dimension)
    if dimension == 3:
        g = contact_value(nu, 3)
        return 8.0 * nu * math.sqrt(6.0 * (1.0 - r * r) * g / (5.0 * math.pi * enskog_viscosity_factor3(nu)))
    g = contact_value(nu)
    return 4.0 * nu * math.sqrt((1.0 - r * r) * g / (math.pi * enskog_viscosity_factor(nu)))


def critical_wavelength(nu: float, r: float, dimension: int = 2) -> float:
    """``lambda_c / d = 2 pi / (k_c d)`` (inf for r = 1)."""
    k = critical_wavenumber(nu, r, dimension)
    return math.inf if k == 0.0 else 2.0 * math.pi / k
