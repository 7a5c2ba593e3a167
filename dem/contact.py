"""The contact law: Hertz normal force, velocity damping, Mindlin tangential force with Coulomb
limit and history, optional rolling resistance - as separate sub-models (LAMMPS GRANULAR style).

Normal force (paper Eq 8, with Eq 9's stiffness generalised to two spheres)::

    F_n = k delta^1.5 - C v_n,    k = 4/3 E* sqrt(R*),    C = alpha sqrt(k m*) delta^(1/4)

with 1/E* = (1-nu_1^2)/E_1 + (1-nu_2^2)/E_2 and 1/R* = 1/r_1 + 1/r_2 (a wall has R* = r,
m* = m: exactly Eq 9). ``v_n`` is the normal relative velocity (negative when approaching).
The damping coefficient grows with delta^(1/4) (Tsuji et al. 1992), so the coefficient of
restitution depends on ``alpha`` only, not on the impact velocity, mass or stiffness:
scaling delta = L x and t = T tau with L = v0 T and T = sqrt(m*/k) L^(-1/4) turns the
contact into the parameter-free oscillator ``x'' = -x^1.5 - alpha x^(1/4) x'``,
``x(0) = 0, x'(0) = 1``, whose rebound speed is e(alpha).

Two damping sub-models choose alpha from the target restitution e:

``"restitution"`` (default, restitution-exact)
    alpha(e) is found once per e by integrating the oscillator above (scipy, rtol 1e-10) and
    solving e(alpha) = e_target with Brent's method. A binary impact then rebounds with the
    target e (up to the time-integration error, < 0.5 % at 50 steps per contact).
``"liggghts"``
    LIGGGHTS 3.8 ``model hertz``: gamma_n = -2 sqrt(5/6) beta sqrt(S_n m*), S_n = 2 E* sqrt(R*
    delta), beta = ln e / sqrt(ln^2 e + pi^2), i.e. alpha = sqrt(5) |beta| in closed form.
    beta is the linear-spring (Hooke) relation, commonly said to be only approximate for Hertz;
    integrating the oscillator shows it is not: sqrt(5)|beta(e)| equals the calibrated alpha(e)
    to 1e-10 relative for e in [0.01, 0.95] (tests/test_dem_contact.py), so both sub-models give
    the target e. ``"restitution"`` stays the default because it is derived from the contact
    law itself (it would stay exact if the damping exponent changed); ``"liggghts"`` is used for
    like-for-like comparisons with LIGGGHTS (identical up to rounding).

Tangential force (Mindlin, as LIGGGHTS ``tangential history``): the shear displacement s is
integrated from the tangential relative velocity at the contact point and projected onto the
current tangent plane each step; F_t = -k_t s - gamma_t v_t with k_t = 8 G* sqrt(R* delta) and
gamma_t = sqrt(2/3) alpha sqrt(k_t m*) (= LIGGGHTS's 2 sqrt(5/6)|beta| sqrt(S_t m*)). When
|k_t s| > mu |F_n| the force is scaled to the Coulomb limit, s is reset to -F_t/k_t and the
damping term is dropped (sliding). History is zeroed when the contact opens.

Rolling resistance (optional, ``rolling_friction > 0``, pairs and walls): constant directional
torque
M_r = -mu_r |F_n| R* w_rel/|w_rel| (EPSD-type, LIGGGHTS ``rolling_friction cdt``).

The friction coefficient is not given in the paper: the default 0.5 (particle-particle and
particle-wall) is an ASSUMPTION, recorded in every result's attributes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from dem._jit import njit, njit_inline
from dem.errors import DemInputError
from dem.material import (
    PEPPERCORN,
    STEEL,
    ElasticMaterial,
    effective_modulus,
    effective_shear_modulus,
)

DAMPING_MODELS = ("restitution", "liggghts")

#: Friction coefficient default: an assumption (the paper gives none).
DEFAULT_FRICTION = 0.5


def liggghts_beta(e: float) -> float:
    """LIGGGHTS damping parameter beta = ln e / sqrt(ln^2 e + pi^2) (<= 0)."""
    if e >= 1.0:
        return 0.0
    le = math.log(e)
    return le / math.sqrt(le * le + math.pi**2)


def restitution_of_alpha(alpha: float) -> float:
    """Coefficient of restitution of the Hertz oscillator x'' = -x^1.5 - alpha x^(1/4) x'.

    Integrated with scipy's DOP853 until the overlap returns to zero (contact ends when the
    overlap, not the force, vanishes - as in LIGGGHTS without ``limitForce``).
    Returns 0 if the spheres never separate.
    """
    from scipy.integrate import solve_ivp

    if alpha == 0.0:
        return 1.0

    def rhs(_t, y):
        x = max(y[0], 0.0)
        return [y[1], -x**1.5 - alpha * x**0.25 * y[1]]

    def ended(_t, y):
        return y[0]

    ended.terminal = True
    ended.direction = -1
    # start just inside the contact with the analytical small-x solution x = t, x' = 1
    t0 = 1e-9
    sol = solve_ivp(rhs, (t0, 100.0), [t0, 1.0], method="DOP853", events=ended,
                    rtol=1e-11, atol=1e-13)
    if sol.t_events[0].size == 0:
        return 0.0
    return float(-sol.y_events[0][0][1])


@lru_cache(maxsize=64)
def calibrated_alpha(e: float) -> float:
    """alpha such that the Hertz + delta^(1/4)-damping contact rebounds with restitution ``e``."""
    from scipy.optimize import brentq

    if not (0.0 < e <= 1.0):
        raise DemInputError(f"coefficient of restitution must be in (0, 1], got {e}")
    if e == 1.0:
        return 0.0
    hi = 1.0
    while restitution_of_alpha(hi) > e:
        hi *= 2.0
        if hi > 1e3:
            raise DemInputError(f"restitution {e} too small to calibrate")
    return float(brentq(lambda a: restitution_of_alpha(a) - e, 0.0, hi, xtol=1e-12, rtol=1e-12))


def damping_alpha(model: str, e: float) -> float:
    """Dimensionless damping alpha of sub-model ``model`` for target restitution ``e``."""
    if model == "restitution":
        return calibrated_alpha(float(e))
    if model == "liggghts":
        return math.sqrt(5.0) * abs(liggghts_beta(float(e)))
    raise DemInputError(f"unknown damping model {model!r}; choose one of {DAMPING_MODELS}")


@dataclass(frozen=True)
class ContactModel:
    """Choice of contact sub-models and their parameters.

    Parameters
    ----------
    particle, wall : ElasticMaterial
        Particle material (E, nu, density) and wall material (E, nu).
    restitution_pp, restitution_pw : float
        Target coefficients of restitution particle-particle and particle-wall (paper: 0.3, 0.5).
    friction_pp, friction_pw : float
        Coulomb friction coefficients (ASSUMPTION: 0.5; the paper gives none).
    damping : str
        ``"restitution"`` (default, restitution-exact) or ``"liggghts"`` (LIGGGHTS 3.8 hertz).
    tangential_damping : bool
        Damp the tangential spring (LIGGGHTS default: on).
    rolling_friction : float
        Rolling-resistance coefficient mu_r (0 = off).
    """

    particle: ElasticMaterial = PEPPERCORN
    wall: ElasticMaterial = STEEL
    restitution_pp: float = 0.3
    restitution_pw: float = 0.5
    friction_pp: float = DEFAULT_FRICTION
    friction_pw: float = DEFAULT_FRICTION
    damping: str = "restitution"
    tangential_damping: bool = True
    rolling_friction: float = 0.0

    def __post_init__(self) -> None:
        if self.damping not in DAMPING_MODELS:
            raise DemInputError(f"unknown damping model {self.damping!r}; "
                                f"choose one of {DAMPING_MODELS}")
        for name in ("restitution_pp", "restitution_pw"):
            e = getattr(self, name)
            if not (0.0 < e <= 1.0):
                raise DemInputError(f"{name} must be in (0, 1], got {e}")
        for name in ("friction_pp", "friction_pw", "rolling_friction"):
            if not (getattr(self, name) >= 0.0):
                raise DemInputError(f"{name} must be >= 0, got {getattr(self, name)}")

    def constants(self, wall_material: ElasticMaterial | None = None) -> np.ndarray:
        """Material constants for the kernel, shape (2, 8): row 0 particle-particle, row 1 wall.

        Columns: E*, G*, alpha_n, alpha_t, mu, mu_roll, 0, 0.
        """
        wall = self.wall if wall_material is None else wall_material
        out = np.zeros((2, 8))
        for row, other, e, mu in ((0, self.particle, self.restitution_pp, self.friction_pp),
                                  (1, wall, self.restitution_pw, self.friction_pw)):
            a = damping_alpha(self.damping, e)
            out[row, 0] = effective_modulus(self.particle, other)
            out[row, 1] = effective_shear_modulus(self.particle, other)
            out[row, 2] = a
            out[row, 3] = math.sqrt(2.0 / 3.0) * a if self.tangential_damping else 0.0
            out[row, 4] = mu
            out[row, 5] = self.rolling_friction
        return out

    def attrs(self) -> dict:
        """Flat attributes for result provenance."""
        return {
            "particle_material": self.particle.name,
            "particle_youngs_modulus_Pa": self.particle.youngs_modulus,
            "particle_poisson_ratio": self.particle.poisson_ratio,
            "particle_density_kg_m3": self.particle.density,
            "particle_density_note": "ASSUMPTION: the paper gives no density "
                                     "(documented literature value)",
            "wall_youngs_modulus_Pa": self.wall.youngs_modulus,
            "wall_poisson_ratio": self.wall.poisson_ratio,
            "restitution_particle_particle": self.restitution_pp,
            "restitution_particle_wall": self.restitution_pw,
            "friction_particle_particle": self.friction_pp,
            "friction_particle_wall": self.friction_pw,
            "friction_note": "ASSUMPTION: the paper gives no friction coefficient; default 0.5",
            "damping_model": self.damping,
            "tangential_damping": int(self.tangential_damping),
            "rolling_friction": self.rolling_friction,
        }


def hertz_stiffness(e_star: float, r_star: float) -> float:
    """k = 4/3 E* sqrt(R*) of F = k delta^1.5 (Eq 9), in N/m^1.5."""
    return 4.0 / 3.0 * e_star * math.sqrt(r_star)


# ----------------------------------------------------------------------------- kernels


@njit
def _pair_constants(ri, rj, mi, mj, e_star, g_star, alpha_n, alpha_t):
    """Constants of the contact of two spheres (radii ri, rj, masses mi, mj): (kn_c, cn_c,
    kt_c, ct_c, R*, m*) with R* = ri rj / (ri + rj), m* likewise, kn_c = 4/3 E* sqrt(R*),
    cn_c = alpha_n sqrt(kn_c m*), kt_c = 8 G* sqrt(R*), ct_c = alpha_t sqrt(kt_c m*). The
    contact blocks compute them for every touching pair and step (:mod:`dem.contact_block`);
    the pair list keeps no constants.

    Square roots and divisions are what the law waits for (one divider serves both): R* and
    m* come from one reciprocal, and ct_c from cn_c's root, as kt_c m* = (6 G*/E*) kn_c m*
    (that factor's root is the same for every pair: hoisted out of a block's loop)."""
    sum_r = ri + rj
    sum_m = mi + mj
    inv = 1.0 / (sum_r * sum_m)
    r_star = ri * rj * sum_m * inv
    m_star = mi * mj * sum_r * inv
    sr = math.sqrt(r_star)
    kn_c = 4.0 / 3.0 * e_star * sr
    root = math.sqrt(kn_c * m_star)
    return (kn_c, alpha_n * root, 8.0 * g_star * sr,
            alpha_t * math.sqrt(6.0 * g_star / e_star) * root, r_star, m_star)


@njit
def _too_deep(delta, ri, rj, kn_c, m_star, dt, overlap_frac):
    """Whether overlap ``delta`` is too large for a stable step: above overlap_frac min(ri, rj),
    or above the overlap at which omega dt = 1 (omega^2 = 1.5 kn_c sqrt(delta) / m*, so that
    delta_max = (m* / (1.5 kn_c dt^2))^2: compared without the division)."""
    b = 1.5 * kn_c * dt * dt
    return (delta > overlap_frac * min(ri, rj)) | (delta * b * b > m_star * m_star)


@njit
def _normal_force(delta, vn, kn_c, cn_c):
    """Hertz normal force with delta^(1/4) damping. Returns (F_n, sqrt(delta), delta^(1/4)).

    delta > 0 overlap (m), vn normal relative velocity (m/s, < 0 approaching),
    kn_c = 4/3 E* sqrt(R*), cn_c = alpha sqrt(kn_c m*).
    """
    sd = math.sqrt(delta)
    q = math.sqrt(sd)
    return kn_c * delta * sd - cn_c * q * vn, sd, q


@njit
def _tangential_force(h0, h1, h2, vt0, vt1, vt2, e0, e1, e2, sd, q, kt_c, ct_c, limit, dt):
    """Mindlin tangential force with Coulomb limit, from the shear history (h0, h1, h2).

    vt: tangential relative velocity at the contact point; e: unit normal; sd = sqrt(delta),
    q = delta^(1/4); kt = kt_c sd, gamma_t = ct_c q; limit = mu |F_n|.
    Returns (F_t0, F_t1, F_t2, s0, s1, s2): the force on i and the new shear history.
    Scalars in and out: a call with array arguments costs reference counting per contact.
    """
    s0 = h0 + vt0 * dt
    s1 = h1 + vt1 * dt
    s2 = h2 + vt2 * dt
    rs = s0 * e0 + s1 * e1 + s2 * e2
    s0 -= rs * e0
    s1 -= rs * e1
    s2 -= rs * e2
    kt = kt_c * sd
    f0 = -kt * s0
    f1 = -kt * s1
    f2 = -kt * s2
    fs2 = f0 * f0 + f1 * f1 + f2 * f2
    if fs2 > limit * limit:
        if fs2 > 0.0:
            ratio = limit / math.sqrt(fs2)
            f0 *= ratio
            f1 *= ratio
            f2 *= ratio
            s0 *= ratio  # = -F_t / k_t, without three divisions
            s1 *= ratio
            s2 *= ratio
    else:
        ct = ct_c * q
        f0 -= ct * vt0
        f1 -= ct * vt1
        f2 -= ct * vt2
    return f0, f1, f2, s0, s1, s2


@njit_inline
def _contact_force(delta, e0, e1, e2, vr0, vr1, vr2, wx, wy, wz, kn_c, cn_c, kt_c, ct_c, mu,
                   h0, h1, h2, dt):
    """One contact (particle-particle or particle-wall): normal and tangential force.

    delta > 0 overlap (m); e unit normal (towards i); vr relative velocity v_i - v_j;
    (wx, wy, wz) = r_i w_i + r_j w_j (a wall: r_i w_i); constants of :mod:`dem.grid`;
    (h0, h1, h2) shear history. Returns (F_n, F_t0, F_t1, F_t2, s0, s1, s2): the normal force,
    the tangential force on i and the new shear history.
    """
    vn = vr0 * e0 + vr1 * e1 + vr2 * e2
    fn, sd, q = _normal_force(delta, vn, kn_c, cn_c)
    # tangential velocity at the contact point: vr - vn e - (r_i w_i + r_j w_j) x e
    vt0 = vr0 - vn * e0 - (wy * e2 - wz * e1)
    vt1 = vr1 - vn * e1 - (wz * e0 - wx * e2)
    vt2 = vr2 - vn * e2 - (wx * e1 - wy * e0)
    ft0, ft1, ft2, s0, s1, s2 = _tangential_force(h0, h1, h2, vt0, vt1, vt2, e0, e1, e2, sd, q,
                                                  kt_c, ct_c, mu * abs(fn), dt)
    return fn, ft0, ft1, ft2, s0, s1, s2


@njit
def _rolling_torque(w0, w1, w2, fn, r_star, mu_r):
    """Constant directional rolling torque on i for relative angular velocity w = w_i - w_j."""
    wm = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    if wm == 0.0 or fn <= 0.0:
        return 0.0, 0.0, 0.0
    s = -mu_r * fn * r_star / wm
    return s * w0, s * w1, s * w2
