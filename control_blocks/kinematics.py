"""Kinematics of the HMF 2020K4 loader crane (thesis sec. 2.3; Paper C, E, F).

Joint space: slew angle theta_s, main angle theta_m, knuckle angle theta_k (rad), telescope
extension x_t (m). Actuator space: theta_s, main cylinder length x_m, knuckle cylinder length x_k,
x_t. All lengths come from a ``CraneGeometry`` built from config, never from constants here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Linkage:
    """Four-bar-like cylinder linkage of Fig. 2.9 / 2.10.

    Main joint (Table 2.3): a=la, b=lb, c=lc, d=ld, f=lf, g=lg. Knuckle joint (Table 2.4), same
    roles: a=lh, b=li, c=lj, d=lk, f=lm, g=ln. ``offset`` is theta~ (1.3 rad main, 3.1086 rad
    knuckle). ``x_min`` .. ``x_max`` is the cylinder's stroke range.
    """

    a: float
    b: float
    c: float
    d: float
    f: float
    g: float
    offset: float
    x_min: float
    x_max: float
    poly: tuple[float, ...]  # Table 2.5 coefficients p9 .. p0 of x(theta)

    def theta(self, x: float) -> float:
        """Joint angle from cylinder length: Eq. 2.47-2.53 (main) / 2.54-2.60 (knuckle)."""
        a, b, c, d, f, g = self.a, self.b, self.c, self.d, self.f, self.g
        ta = math.acos((a * a + c * c - b * b) / (2 * a * c))  # 2.47 / 2.54
        tb = math.acos((a * a + d * d - x * x) / (2 * a * d))  # 2.48 / 2.55
        tc = ta - tb  # 2.49 / 2.56
        le = math.sqrt(c * c + d * d - 2 * c * d * math.cos(tc))  # 2.50 / 2.57
        td = math.acos((le * le + g * g - f * f) / (2 * le * g))  # 2.51 / 2.58
        te = math.acos((b * b + le * le - x * x) / (2 * b * le))  # 2.52 / 2.59
        return td + te - self.offset  # 2.53 / 2.60

    def dtheta_dx(self, x: float) -> float:
        """d theta / d x by the chain rule through Eq. 2.47-2.60 (the seed's Eq. 2.62-2.68)."""
        a, b, c, d, f, g = self.a, self.b, self.c, self.d, self.f, self.g
        ta = math.acos((a * a + c * c - b * b) / (2 * a * c))
        zb = (a * a + d * d - x * x) / (2 * a * d)
        tb = math.acos(zb)
        dtb = x / (a * d * math.sqrt(1 - zb * zb))  # 2.63
        tc = ta - tb
        dtc = -dtb  # 2.64
        le = math.sqrt(c * c + d * d - 2 * c * d * math.cos(tc))
        dle = c * d * math.sin(tc) * dtc / le  # 2.65
        zd = (le * le + g * g - f * f) / (2 * le * g)
        dzd = (le * le - g * g + f * f) / (2 * le * le * g) * dle
        dtd = -dzd / math.sqrt(1 - zd * zd)  # 2.66
        ze = (b * b + le * le - x * x) / (2 * b * le)
        dze = (le * le - b * b + x * x) / (2 * b * le * le) * dle - x / (b * le)
        dte = -dze / math.sqrt(1 - ze * ze)  # 2.67
        return dtd + dte  # 2.68

    def x_exact(self, theta: float) -> float:
        """Exact inverse actuator kinematics: solve theta(x) = theta on the stroke.

        theta(x) rises monotonically over the stroke and its derivative is known (Eq. 2.68),
        so Newton's method converges in a few steps; each step is kept inside a bracket that
        bisection shrinks whenever Newton would leave it, so it cannot diverge. (A plain
        root finder, not scipy's brentq: the controller should not import scipy for this.)
        """
        lo, hi = self.theta(self.x_min), self.theta(self.x_max)
        if not lo <= theta <= hi:
            raise ValueError(
                f"joint angle {theta:.6g} rad is outside the stroke range [{lo:.6g}, {hi:.6g}]"
            )
        a, b = self.x_min, self.x_max
        x = a + (b - a) * (theta - lo) / (hi - lo) if hi > lo else a
        for _ in range(100):
            r = self.theta(x) - theta
            if r > 0.0:
                b = x
            else:
                a = x
            step = r / self.dtheta_dx(x)
            x_new = x - step
            if not a < x_new < b:  # Newton left the bracket: bisect instead
                x_new = 0.5 * (a + b)
            if abs(x_new - x) <= 1e-13 or b - a <= 1e-13:
                return x_new
            x = x_new
        return x

    def x_poly(self, theta: float) -> float:
        """Inverse actuator kinematics by the seed's 9th-order fit, Eq. 2.61 and Table 2.5."""
        x = 0.0
        for p in self.poly:  # Horner, p9 first
            x = x * theta + p
        return x

    def theta_dagger(self, x: float) -> float:
        """Cylinder-rate factor dx/dtheta, Eq. 2.69; x_dot = theta_dagger * theta_dot (2.70)."""
        return 1.0 / self.dtheta_dx(x)

    @property
    def theta_range(self) -> tuple[float, float]:
        return self.theta(self.x_min), self.theta(self.x_max)


@dataclass(frozen=True)
class CraneGeometry:
    """DH lengths of Table 2.1 (planar naming; Table 2.6 uses the same numbers) and linkages."""

    l1: float
    l2: float
    l3: float
    l4: float
    l5: float
    l6: float
    main: Linkage
    knuckle: Linkage
    slew_pinion_radius: float

    # ---- forward kinematics ----
    def forward_planar(self, th_m: float, th_k: float, x_t: float = 0.0) -> tuple[float, float]:
        """Tip (x, z) in the boom plane with telescope, Eq. 2.28-2.29."""
        cm, sm = math.cos(th_m), math.sin(th_m)
        cmk, smk = math.cos(th_m + th_k), math.sin(th_m + th_k)
        x = -self.l1 + self.l3 * cm - self.l4 * sm + (self.l5 + x_t) * cmk + self.l6 * smk
        z = self.l2 + self.l3 * sm + self.l4 * cm + (self.l5 + x_t) * smk - self.l6 * cmk
        return x, z

    def forward_3d(
        self, th_s: float, th_m: float, th_k: float, x_t: float = 0.0
    ) -> tuple[float, float, float]:
        """Tip (x, y, z) with slew, Eq. 2.73-2.75 (the telescope adds to l3x as in Eq. 2.28)."""
        r, z = self.forward_planar(th_m, th_k, x_t)
        return math.cos(th_s) * r, math.sin(th_s) * r, z

    # ---- inverse kinematics ----
    def inverse_planar(self, x_tip: float, z_tip: float, x_t: float = 0.0) -> tuple[float, float]:
        """(theta_m, theta_k) for a tip position at fixed x_t, elbow-up: Eq. 2.30-2.46.

        Raises ValueError when the point is out of reach for this telescope length.
        """
        l3, l4, l5, l6 = self.l3, self.l4, self.l5, self.l6
        r2 = (x_tip + self.l1) ** 2 + (z_tip - self.l2) ** 2  # 2.30
        a = 2 * (l3 * l5 - l4 * l6 + l3 * x_t)  # 2.33
        b = 2 * (l3 * l6 + l4 * l5 + l4 * x_t)  # 2.34
        c = l3**2 + l4**2 + l5**2 + l6**2 + 2 * l5 * x_t + x_t**2  # 2.35
        disc = a * a + b * b - c * c + 2 * c * r2 - r2 * r2
        if disc < 0:
            raise ValueError(f"tip ({x_tip:.4g}, {z_tip:.4g}) m is out of reach at x_t={x_t:.4g}")
        root = math.sqrt(disc)
        den = a - c + r2
        th_k = min(2 * math.atan2(b + root, den), 2 * math.atan2(b - root, den))  # 2.36-2.37
        d = l5 * math.sin(th_k) - l6 * math.cos(th_k) + x_t * math.sin(th_k) + l4  # 2.42
        e = l5 * math.cos(th_k) + l6 * math.sin(th_k) + x_t * math.cos(th_k) + l3  # 2.43
        cm = d * z_tip - d * self.l2 + e * x_tip + e * self.l1  # 2.44 (times D^2 + E^2)
        sm = e * z_tip - e * self.l2 - d * x_tip - d * self.l1  # 2.45 (times D^2 + E^2)
        return math.atan2(sm, cm), th_k  # 2.46

    def inverse_3d(
        self, x_tip: float, y_tip: float, z_tip: float, x_t: float = 0.0
    ) -> tuple[float, float, float]:
        """(theta_s, theta_m, theta_k): slew from atan2(y, x), then the planar inverse.

        Assumes the tip is in front of the slew axis (positive radius in Eq. 2.73-2.74), the
        crane's working side; over or behind the axis theta_s is ambiguous.
        """
        th_s = math.atan2(y_tip, x_tip)
        th_m, th_k = self.inverse_planar(math.hypot(x_tip, y_tip), z_tip, x_t)
        return th_s, th_m, th_k

    # ---- velocity kinematics ----
    def jacobian_3d(self, th_s: float, th_m: float, th_k: float, x_t: float = 0.0) -> np.ndarray:
        """J = d(x, y, z)_tip / d(theta_s, theta_m, theta_k), Eq. 2.78-2.87.

        Eq. 2.87 is printed with the opposite sign; d z_tip / d theta_k = l3x c(m+k) + l3z s(m+k)
        follows from Eq. 2.75 and is what the finite-difference test confirms.
        """
        l1x, l2x, l2z, l3z = self.l1, self.l3, self.l4, self.l6
        l3x = self.l5 + x_t
        cs, ss = math.cos(th_s), math.sin(th_s)
        cm, sm = math.cos(th_m), math.sin(th_m)
        cmk, smk = math.cos(th_m + th_k), math.sin(th_m + th_k)
        radial = -l1x + l2x * cm - l2z * sm + l3x * cmk + l3z * smk
        d_m = -l2x * sm - l2z * cm - l3x * smk + l3z * cmk
        d_k = -l3x * smk + l3z * cmk
        return np.array(
            [
                [-ss * radial, cs * d_m, cs * d_k],  # 2.79-2.81
                [cs * radial, ss * d_m, ss * d_k],  # 2.82-2.84
                [
                    0.0,
                    l2x * cm - l2z * sm + l3x * cmk + l3z * smk,
                    l3x * cmk + l3z * smk,
                ],  # 2.85-2.87
            ]
        )

    def planar_determinant(self, th_k: float, x_t: float = 0.0) -> float:
        """Determinant of the boom plane's Jacobian (m^2), the denominator of Eq. 2.95-2.100:
        zero when the knuckle boom is stretched in line with the main boom (a singularity)."""
        l2x, l2z, l3z = self.l3, self.l4, self.l6
        l3x = self.l5 + x_t
        ck, sk = math.cos(th_k), math.sin(th_k)
        return -l2x * l3x * sk + l2x * l3z * ck + l2z * l3x * ck + l2z * l3z * sk

    def joint_rates(
        self,
        th_s: float,
        th_m: float,
        th_k: float,
        vx: float,
        vy: float,
        vz: float,
        x_t: float = 0.0,
    ) -> tuple[float, float, float]:
        """J^-1 (vx, vy, vz): Eq. 2.89-2.100 in scalar form (no arrays, for the 10 ms loop).

        The seed's Eq. 2.98-2.99 print c(theta_m + theta_m); it is c(theta_m + theta_k), as the
        derivation and the finite-difference test show.
        """
        l2x, l2z, l3z = self.l3, self.l4, self.l6
        l3x = self.l5 + x_t
        cs, ss = math.cos(th_s), math.sin(th_s)
        cm, sm = math.cos(th_m), math.sin(th_m)
        ck, sk = math.cos(th_k), math.sin(th_k)
        cmk, smk = math.cos(th_m + th_k), math.sin(th_m + th_k)
        radial = -self.l1 + l2x * cm - l2z * sm + l3x * cmk + l3z * smk
        den = -l2x * l3x * sk + l2x * l3z * ck + l2z * l3x * ck + l2z * l3z * sk
        tip_arm = l3x * cmk + l3z * smk
        boom = l2x * cm - l2z * sm + l3x * cmk + l3z * smk
        horizontal = cs * vx + ss * vy  # the radial component of the tip velocity
        rate_s = (-ss * vx + cs * vy) / radial  # Eq. 2.89, 2.92-2.94
        rate_m = (-tip_arm * horizontal + (-l3x * smk + l3z * cmk) * vz) / den  # 2.90, 2.95-2.97
        rate_k = (boom * horizontal + (l2x * sm + l2z * cm + l3x * smk - l3z * cmk) * vz) / den
        return rate_s, rate_m, rate_k

    def inverse_jacobian_3d(
        self, th_s: float, th_m: float, th_k: float, x_t: float = 0.0
    ) -> np.ndarray:
        """J^-1 in closed form, Eq. 2.88-2.100 (the columns are ``joint_rates`` of unit
        tip velocities)."""
        units = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
        return np.array([self.joint_rates(th_s, th_m, th_k, *u, x_t) for u in units]).T
