"""The seated leg: exact two-link kinematics mapping Table 2's hip and knee laws into a vertical force.

This module owns the leg geometry and the leg's generalised force.  The leg is
a planar two-link chain: the hip joint rides with the pelvis, the ankle with
the calf+foot mass.  The ankle sits at horizontal distance ``X`` ahead of the
hip and ``h`` below it.  Leg compression ``delta`` (pelvis moving down toward
the foot) lowers ``h``; the knee rises and both joints flex.  By virtual work
the leg pushes pelvis and foot apart with

    F = n_legs * sum_j J_j * (tau_j(theta_j) + c_j * theta_j_dot),   J_j = d theta_j / d delta,

with theta_j the flexion from the 1 g posture (where the joint torques are
zero).  Foot held (default): ``X`` is fixed, so ``h`` alone sets the angles.
Foot sliding: the foot is frictionless and massless horizontally, so the
horizontal generalised force vanishes, which gives the foot's speed

    X_dot = -(sum_j K_j tau_j + sum_j c_j K_j J_j delta_dot) / sum_j c_j K_j^2,   K_j = d theta_j / d X,

(the sliding variants need joint damping > 0).  ``exact=0`` uses the
Jacobian of the 1 g posture throughout (the small-angle variant, foot held).
See docs/MODEL.md for the derivation.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .params import HIP_EXT_LINEAR, HIP_FLEX, KNEE_EXT, KNEE_FLEX

_EPS = 1e-9
#: The knee's included angle is held within these limits (rad) in the kinematics, so the Jacobians stay
#: bounded when an extreme crash drives the chain toward full extension or full folding.
KNEE_ANGLE_LIMITS = (np.radians(15.0), np.radians(178.0))
#: The leg's kinematics saturate where the knee's included angle opens to this value (rad), on either side of
#: the 1 g posture: past over centre (the hip far below the ankle) or with the pelvis far above its 1 g place.
#: Beyond it the chain is held at that posture (docs/MODEL.md section 4, "Saturation"): its elastic force keeps
#: its value there and its Jacobians theirs, so the force stays bounded short of the straight-leg singularity.
KNEE_SATURATION_RAD = float(KNEE_ANGLE_LIMITS[1])


@dataclass(frozen=True)
class LegGeometry:
    """Per-system constants of the leg derived once from the 1 g posture."""

    thigh_m: np.ndarray
    shank_m: np.ndarray
    horiz_m: np.ndarray      # X0: hip-to-ankle horizontal distance at 1 g
    height0_m: np.ndarray    # h0: hip above ankle at 1 g
    alpha0: np.ndarray       # thigh inclination below horizontal at 1 g
    phi0: np.ndarray         # knee included angle at 1 g
    j_hip0: np.ndarray       # d theta_hip / d delta at 1 g
    j_knee0: np.ndarray
    exact: np.ndarray        # 1.0 exact kinematics, 0.0 small-angle
    sliding: np.ndarray      # 1.0 foot slides freely, 0.0 foot held
    scale: np.ndarray        # n_legs * coupled
    c_hip: np.ndarray
    c_knee: np.ndarray

    def __post_init__(self):
        self.refresh()

    def refresh(self, rows=None) -> None:
        """Recompute the inverse kinematics' constants from the arrays (after rows of them changed in place);
        with ``rows`` (indices), only those rows' constants, in place (each bitwise a full refresh's)."""
        if rows is not None and "_sum_sq" in self.__dict__:
            r = np.asarray(rows, dtype=np.intp)
            lt, ls = self.thigh_m[r], self.shank_m[r]
            self._sum_sq[r] = lt * lt + ls * ls
            self._diff_sq[r] = lt * lt - ls * ls
            self._inv_2ll[r] = 1.0 / (2 * lt * ls)
            self._inv_2lt[r] = 1.0 / (2 * lt)
            self._ll[r] = lt * ls
            self._rsat_sq[r] = lt * lt + ls * ls - 2 * lt * ls * _COS_KNEE_SAT
            object.__setattr__(self, "_all_exact_held",
                               bool(np.all(self.exact >= 0.5) and not np.any(self.sliding > 0.5)))
            return
        lt, ls = self.thigh_m, self.shank_m
        object.__setattr__(self, "_sum_sq", lt * lt + ls * ls)
        object.__setattr__(self, "_diff_sq", lt * lt - ls * ls)
        object.__setattr__(self, "_inv_2ll", 1.0 / (2 * lt * ls))
        object.__setattr__(self, "_inv_2lt", 1.0 / (2 * lt))
        object.__setattr__(self, "_ll", lt * ls)
        # the hip-to-ankle distance squared at which the chain saturates (KNEE_SATURATION_RAD)
        object.__setattr__(self, "_rsat_sq", lt * lt + ls * ls - 2 * lt * ls * _COS_KNEE_SAT)
        # every system exact with the foot held: the step's fast path (:func:`held_force`) applies
        object.__setattr__(self, "_all_exact_held", bool(np.all(self.exact >= 0.5) and not np.any(self.sliding > 0.5)))


@dataclass(frozen=True)
class LegKinematics:
    theta_hip: np.ndarray
    theta_knee: np.ndarray
    j_hip: np.ndarray        # d theta / d delta
    j_knee: np.ndarray
    k_hip: np.ndarray        # d theta / d X
    k_knee: np.ndarray


_COS_KNEE_MIN, _COS_KNEE_MAX = float(np.cos(KNEE_ANGLE_LIMITS[0])), float(np.cos(KNEE_ANGLE_LIMITS[1]))
_COS_KNEE_SAT = float(np.cos(KNEE_SATURATION_RAD))


def saturation_height(g: LegGeometry, foot_x):
    """The largest hip-above-ankle height magnitude |h| (m) the chain takes with the ankle ``foot_x`` ahead of
    the hip: where the knee opens to :data:`KNEE_SATURATION_RAD` (0 when the foot is already farther away)."""
    return np.sqrt(np.maximum(g._rsat_sq - foot_x * foot_x, 0.0))


def saturated_height(g: LegGeometry, delta, foot_x):
    """The hip-above-ankle height ``h0 - delta`` held within +-:func:`saturation_height` (the posture the
    kinematics are evaluated at)."""
    hl = saturation_height(g, foot_x)
    return np.maximum(np.minimum(g.height0_m - delta, hl), -hl)


def geometry(params) -> LegGeometry:
    lt, ls = params.thigh_length_m, params.shank_length_m
    a0, phi0 = params.thigh_angle_rad, params.knee_angle_rad
    beta0 = phi0 - np.pi / 2 - a0  # shank forward tilt from vertical
    knee_x, knee_y = lt * np.cos(a0), -lt * np.sin(a0)
    ankle_x, ankle_y = knee_x + ls * np.sin(beta0), knee_y - ls * np.cos(beta0)
    horiz, h0 = ankle_x, -ankle_y
    if np.any(horiz <= 0) or np.any(h0 <= 0):
        i = int(np.argmax((horiz <= 0) | (h0 <= 0)))
        raise ValueError(
            f"leg posture puts the ankle behind or above the hip (system {i}: thigh_angle_rad="
            f"{a0[i]!r}, knee_angle_rad={phi0[i]!r})"
        )
    sliding = params.leg_sliding
    scale = params.leg_count * params.leg_coupled
    no_damping = (sliding > 0.5) & (scale > 0) & (params.hip_damping + params.knee_damping <= 0)
    if np.any(no_damping):
        i = int(np.argmax(no_damping))
        raise ValueError(f"a sliding foot needs hip_damping + knee_damping > 0 (system {i})")
    bad = (sliding > 0.5) & (params.leg_exact < 0.5)
    if np.any(bad):
        raise ValueError(f"the small-angle leg is defined with the foot held only (system {int(np.argmax(bad))})")
    zeros = np.zeros_like(lt)
    base = LegGeometry(lt, ls, horiz, h0, a0, phi0, zeros, zeros, np.ones_like(lt), sliding, scale,
                       params.hip_damping, params.knee_damping)
    k = _exact(base, zeros, horiz)
    return LegGeometry(lt, ls, horiz, h0, a0, phi0, k.j_hip, k.j_knee, params.leg_exact.copy(), sliding,
                       scale, params.hip_damping, params.knee_damping)


def _exact(g: LegGeometry, delta, foot_x) -> LegKinematics:
    """Flexion angles and their derivatives in delta and X, exact two-link, at the saturated posture."""
    h = saturated_height(g, delta, foot_x)
    d = foot_x
    r2 = d * d + h * h
    r = np.sqrt(r2)
    lo, hi = -1 + _EPS, 1 - _EPS
    cphi = np.minimum(np.maximum((g._sum_sq - r2) * g._inv_2ll, _COS_KNEE_MAX), _COS_KNEE_MIN)
    phi = np.arccos(cphi)
    cpsi = np.minimum(np.maximum((g._diff_sq + r2) * g._inv_2lt / r, lo), hi)
    psi = np.arccos(cpsi)
    alpha = np.arctan2(h, d) - psi
    dpsi_dr = -g._inv_2lt * (1 - g._diff_sq / r2) / np.sqrt(1 - cpsi * cpsi)
    inv_sin = 1.0 / (g._ll * np.sin(phi))
    return LegKinematics(
        theta_hip=g.alpha0 - alpha,
        theta_knee=g.phi0 - phi,
        j_hip=d / r2 - dpsi_dr * h / r,       # = d alpha / d h
        j_knee=h * inv_sin,
        k_hip=h / r2 + dpsi_dr * d / r,       # = -d alpha / d X
        k_knee=-d * inv_sin,
    )


def kinematics(g: LegGeometry, delta, foot_x=None) -> LegKinematics:
    """Angles and Jacobians, exact or small-angle per system; ``foot_x`` defaults to the 1 g value."""
    kin = _exact(g, delta, g.horiz_m if foot_x is None else foot_x)
    lin = g.exact < 0.5
    if np.any(lin):
        zero = np.zeros_like(delta)
        # held where the exact chain (foot at its 1 g place) saturates past over centre (its extension law,
        # exp(2 |theta|), stays mild on the other side, where its rebounds go farther than the exact chain's limit)
        d_lin = np.minimum(delta, g.height0_m + saturation_height(g, g.horiz_m))
        kin = LegKinematics(np.where(lin, g.j_hip0 * d_lin, kin.theta_hip),
                            np.where(lin, g.j_knee0 * d_lin, kin.theta_knee),
                            np.where(lin, g.j_hip0, kin.j_hip), np.where(lin, g.j_knee0, kin.j_knee),
                            np.where(lin, zero, kin.k_hip), np.where(lin, zero, kin.k_knee))
    return kin


def hip_torque(theta):
    """Table 2 hip law, N m (flexion positive, restoring)."""
    a, b = HIP_FLEX
    return np.where(theta >= 0, a * np.expm1(b * np.maximum(theta, 0.0)), HIP_EXT_LINEAR * np.minimum(theta, 0.0))


def knee_torque(theta):
    """Table 2 knee law, N m (flexion positive; extension law applied to |theta|)."""
    af, bf = KNEE_FLEX
    ae, be = KNEE_EXT
    return np.where(theta >= 0, af * np.expm1(bf * np.maximum(theta, 0.0)),
                    -ae * np.expm1(be * np.maximum(-theta, 0.0)))


def hip_energy(theta):
    a, b = HIP_FLEX
    tp = np.maximum(theta, 0.0)
    tn = np.minimum(theta, 0.0)
    return a * (np.expm1(b * tp) / b - tp) + 0.5 * HIP_EXT_LINEAR * tn * tn


def knee_energy(theta):
    af, bf = KNEE_FLEX
    ae, be = KNEE_EXT
    tp = np.maximum(theta, 0.0)
    tn = np.maximum(-theta, 0.0)
    return af * (np.expm1(bf * tp) / bf - tp) + ae * (np.expm1(be * tn) / be - tn)


@dataclass(frozen=True)
class LegResponse:
    force_N: np.ndarray         # compression positive
    foot_rate_mps: np.ndarray   # X_dot (0 when the foot is held)
    energy_J: np.ndarray        # elastic energy in the joints
    dissipation_W: np.ndarray   # power dissipated by the joint dampers


def held_force(g: LegGeometry, delta, delta_dot, foot_x):
    """Leg force for systems with exact kinematics and the foot held (``g._all_exact_held``).

    The simulator's hot path: the same kinematics as :func:`_exact` and the same laws as
    :func:`hip_torque` and :func:`knee_torque`, without the foot-sliding terms, with
    ``sin(phi)`` taken as ``sqrt(1 - cos(phi)**2)`` and one ``expm1`` for the knee's two
    branches (equal to :func:`response` to round-off).
    """
    d = foot_x
    r2 = d * d
    hl = g._rsat_sq - r2                             # the saturation: |h| <= saturation_height(g, d)
    np.maximum(hl, 0.0, out=hl)
    np.sqrt(hl, out=hl)
    h_free = g.height0_m - delta
    h = np.minimum(h_free, hl)
    np.negative(hl, out=hl)
    np.maximum(h, hl, out=h)
    # the joints do not move while the chain is held at the saturation: their dampers then carry nothing
    delta_dot = delta_dot * (h == h_free)
    r2 += h * h
    r = np.sqrt(r2)
    cphi = g._sum_sq - r2
    cphi *= g._inv_2ll
    np.maximum(cphi, _COS_KNEE_MAX, out=cphi)
    np.minimum(cphi, _COS_KNEE_MIN, out=cphi)
    phi = np.arccos(cphi)
    cpsi = g._diff_sq + r2
    cpsi *= g._inv_2lt
    cpsi /= r
    np.maximum(cpsi, -1 + _EPS, out=cpsi)
    np.minimum(cpsi, 1 - _EPS, out=cpsi)
    theta_hip = np.arctan2(h, d)
    theta_hip -= np.arccos(cpsi)                     # alpha
    np.subtract(g.alpha0, theta_hip, out=theta_hip)
    theta_knee = np.subtract(g.phi0, phi, out=phi)
    # d alpha / d h = d / r2 - dpsi_dr h / r,  dpsi_dr = -(1 - diff_sq / r2) / (2 lt sqrt(1 - cpsi^2))
    spsi = cpsi * cpsi
    np.subtract(1.0, spsi, out=spsi)
    np.sqrt(spsi, out=spsi)
    q = g._diff_sq / r2
    np.subtract(1.0, q, out=q)
    q *= g._inv_2lt
    q /= spsi
    q *= h
    q /= r
    j_hip = d / r2
    j_hip += q
    # d phi-flexion / d h = h / (lt ls sin(phi))
    sphi = cphi * cphi
    np.subtract(1.0, sphi, out=sphi)
    np.sqrt(sphi, out=sphi)
    sphi *= g._ll
    j_knee = np.divide(h, sphi, out=sphi)
    # hip: a expm1(b theta) in flexion, linear in extension (one of the two terms is 0)
    a, b = HIP_FLEX
    tp = np.maximum(theta_hip, 0.0)
    tp *= b
    tau_h = np.expm1(tp, out=tp)
    tau_h *= a
    tn = np.minimum(theta_hip, 0.0)
    tn *= HIP_EXT_LINEAR
    tau_h += tn
    # knee: flexion af expm1(bf theta), extension -ae expm1(be |theta|), one expm1
    af, bf = KNEE_FLEX
    ae, be = KNEE_EXT
    flex = theta_knee >= 0
    arg = np.maximum(theta_knee, 0.0)
    arg *= bf
    tn = np.negative(theta_knee, out=tn)
    np.maximum(tn, 0.0, out=tn)
    tn *= be
    arg += tn
    tau_k = np.expm1(arg, out=arg)
    tau_k *= np.where(flex, af, -ae)
    # force = scale (J_h (tau_h + c_h J_h ddelta) + J_k (tau_k + c_k J_k ddelta))
    rate = j_hip * delta_dot
    rate *= g.c_hip
    tau_h += rate
    tau_h *= j_hip
    np.multiply(j_knee, delta_dot, out=rate)
    rate *= g.c_knee
    tau_k += rate
    tau_k *= j_knee
    tau_h += tau_k
    tau_h *= g.scale
    return tau_h


def response(g: LegGeometry, delta, delta_dot, foot_x=None, energy: bool = True) -> LegResponse:
    """Leg force, foot sliding speed, joint energy and damper power at (delta, delta_dot, X).

    ``energy=False`` skips the energy and power (the simulator's hot path).
    """
    kin = kinematics(g, delta, foot_x)
    tau_h, tau_k = hip_torque(kin.theta_hip), knee_torque(kin.theta_knee)
    # the compression beyond the saturation (0 within it; the small-angle leg saturates with the exact chain
    # whose foot is at its 1 g place), over which the joints are held still
    x = g.horiz_m if foot_x is None else foot_x
    lin = g.exact < 0.5
    h_free = g.height0_m - delta
    excess = np.where(lin, np.maximum(h_free, -saturation_height(g, g.horiz_m)), saturated_height(g, delta, x)) - h_free
    held = excess != 0.0
    if np.any(held):
        delta_dot = np.where(held, 0.0, delta_dot)
    slide = g.sliding > 0.5
    if np.any(slide):
        num = kin.k_hip * tau_h + kin.k_knee * tau_k + (g.c_hip * kin.k_hip * kin.j_hip +
                                                         g.c_knee * kin.k_knee * kin.j_knee) * delta_dot
        den = g.c_hip * kin.k_hip ** 2 + g.c_knee * kin.k_knee ** 2
        xdot = np.where(slide, -num / np.where(slide, den, 1.0), 0.0)
    else:
        xdot = np.zeros_like(delta)
    rate_h = kin.j_hip * delta_dot + kin.k_hip * xdot
    rate_k = kin.j_knee * delta_dot + kin.k_knee * xdot
    force = g.scale * (kin.j_hip * (tau_h + g.c_hip * rate_h) + kin.j_knee * (tau_k + g.c_knee * rate_k))
    if not energy:
        return LegResponse(force, xdot, None, None)
    stored = g.scale * (hip_energy(kin.theta_hip) + knee_energy(kin.theta_knee))
    # past the saturation the elastic force is held, so the energy grows linearly with the excess compression
    if np.any(held):
        stored = stored + np.where(held, g.scale * (kin.j_hip * tau_h + kin.j_knee * tau_k) * excess, 0.0)
    power = g.scale * (g.c_hip * rate_h ** 2 + g.c_knee * rate_k ** 2)
    return LegResponse(force, xdot, stored, power)


def leg_force(g: LegGeometry, delta, delta_dot, foot_x=None):
    """Leg force (N, compression positive: pushes pelvis up and foot down)."""
    return response(g, delta, delta_dot, foot_x).force_N


def leg_energy(g: LegGeometry, delta, foot_x=None):
    """Elastic energy stored in the leg joints (J)."""
    return response(g, delta, np.zeros_like(delta), foot_x).energy_J


def leg_linearisation(g: LegGeometry):
    """Stiffness (N/m) and damping (N s/m) of the leg at the 1 g posture (flexion side).

    For a sliding foot the damping is the one seen with the foot moving freely
    (Schur complement of the joint damping over the foot's coordinate).
    """
    kin = _exact(g, np.zeros_like(g.thigh_m), g.horiz_m)
    jh, jk = g.j_hip0, g.j_knee0
    k = g.scale * (HIP_FLEX[0] * HIP_FLEX[1] * jh ** 2 + KNEE_FLEX[0] * KNEE_FLEX[1] * jk ** 2)
    c_held = g.c_hip * jh ** 2 + g.c_knee * jk ** 2
    cross = g.c_hip * kin.k_hip * jh + g.c_knee * kin.k_knee * jk
    cxx = g.c_hip * kin.k_hip ** 2 + g.c_knee * kin.k_knee ** 2
    c_slide = c_held - cross ** 2 / np.where(cxx > 0, cxx, 1.0)
    c = g.scale * np.where(g.sliding > 0.5, c_slide, c_held)
    return k, c
