"""Contact laws: EDEM Hertz–Mindlin (no slip) with JKR cohesion, plain Hertz–Mindlin, hysteretic JKR.

Scalar ``@njit`` functions only; model ids: 0 = "edem-jkr", 1 = "hertz-mindlin", 2 = "jkr-hysteretic";
friction limits: 0 = "edem", 1 = "thornton", 2 = "hertz" (the names live in ``dem_run.engine``).

Normal law (docs/physics.md §3): contact radius a on the stable branch of delta = a^2/R - sqrt(4 pi gamma a/E),
F = 4 E a^3/(3 R) - 4 sqrt(pi gamma E a^3); gamma = 0 is Hertz (a = sqrt(R delta)). The root is found by Halley's
iteration (Newton's where Halley's would jump far) warm-started from the previous step's a: delta(a) is convex, so
Newton from any point right of the root decreases monotonically to it, and one step from a point left of it (but on
the stable branch) lands right of it; near the root Halley's cubic convergence needs one iteration fewer.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

PI = math.pi
DAMP = 2.0 * math.sqrt(5.0 / 6.0)
# EDEM's cut-off contact radius: a_c^3 = (9 pi gamma R^2 / (2 E)) (3/4 - 1/sqrt 2)
AC_COEF = 4.5 * (0.75 - 1.0 / math.sqrt(2.0))


@njit(cache=True)
def jkr_delta_c(R, E, g):
    """EDEM's most negative overlap with non-zero force (0 for g = 0)."""
    if g <= 0.0:
        return 0.0
    ac = np.cbrt(AC_COEF * PI * g * R * R / E)
    return ac * ac / R - math.sqrt(4.0 * PI * g * ac / E)


@njit(cache=True)
def jkr_delta_min(R, E, g):
    """Minimum overlap of the JKR curve (the turning point c = 1/4): displacement-controlled pull-off."""
    if g <= 0.0:
        return 0.0
    am = np.cbrt(0.25 * PI * g * R * R / E)
    return am * am / R - math.sqrt(4.0 * PI * g * am / E)


@njit(cache=True, inline="always")
def jkr_k(g, E):
    """k = sqrt(4 pi gamma / E*) of the JKR curve delta = a^2/R - k sqrt(a) (a constant of the material pair)."""
    return math.sqrt(4.0 * PI * g / E)


@njit(cache=True, inline="always")
def shear_ratio(G, E):
    """rt = sqrt(4 G*/E*) = sqrt(S_t / S_n): the tangential damping coefficient over the normal one."""
    return math.sqrt(4.0 * G / E)


@njit(cache=True)
def jkr_radius(delta, R, E, g, a_warm):
    """Contact radius on the stable branch for overlap delta (>= delta_min), iterated from a_warm (<= 0: cold)."""
    sq = jkr_sqrt_radius(delta, R, jkr_k(g, E), a_warm)
    return sq * sq


@njit(cache=True, inline="always")
def jkr_sqrt_radius(delta, R, k, a_warm):
    """sqrt(a) of the stable-branch contact radius, k = sqrt(4 pi gamma / E*) (see jkr_sqrt_radius_inv)."""
    return jkr_sqrt_radius_inv(delta, R, 1.0 / R, k, a_warm)


@njit(cache=True, inline="always")
def _jkr_f(sq, inv_r, k, delta):
    """f(s) = s^4/R - k s - delta of jkr_sqrt_radius_inv and its first two derivatives: (s^2, f, f', f'')."""
    s2 = sq * sq
    s3r = s2 * sq * inv_r
    return s2, s3r * sq - k * sq - delta, 4.0 * s3r - k, 12.0 * s2 * inv_r


@njit(cache=True, inline="always")
def _halley_step(sq, inv_r, f, fp, fpp):
    """Halley's step h from s, and whether s - h is within ~1e-16 relative of the root by the step's predicted
    error |K| h^3: 12 f'^2 |K| = |3 f''^2 - 2 f3 f'| with the third derivative f3 = 24 s/R (no division)."""
    step = 2.0 * f * fp / (2.0 * fp * fp - f * fpp)
    kk = abs(3.0 * fpp * fpp - 48.0 * sq * inv_r * fp)
    return step, kk * abs(step * step * step) <= 1.2e-15 * fp * fp * (sq - step)


@njit(cache=True, inline="always")
def jkr_sqrt_radius_inv(delta, R, inv_r, k, a_warm):
    """sqrt(a) of the stable-branch contact radius, k = sqrt(4 pi gamma / E*), inv_r = 1/R.

    The iteration runs on s = sqrt(a): delta = s^4/R - k s has no square root per iteration, is convex in s > 0, and
    its turning point s^3 = kR/4 is the same as a's (16 a^3 = k^2 R^2). Returning s saves the caller the
    square root of a^3 in the adhesive force.

    Halley's iteration (one division per step, like Newton's, and cubic convergence): from the previous step's
    root (relative change ~1e-3 per step in a relaxing bed) it needs 1-2 iterations where Newton needs 3. The
    warm-started case runs two Halley steps straight, without the loop's tests (99.4 % of the contacts of the
    settled 20k bed: 16 instead of 40 ns per root), and hands anything else to the loop. It is
    used where it moves less than twice Newton's step (f f'' < f'^2); elsewhere (far right of the root, or a cold
    start) the step is Newton's, which decreases monotonically to the root from the right. Each loop stops as soon
    as the predicted relative error of the step just taken is below 1e-16 (written without a division): Halley's
    e' = |f''^2/(4 f'^2) - f'''/(6 f')| h^3, Newton's e' = f''/(2 f') h^2.
    """
    a = a_warm
    if a > 0.0 and 16.0 * a * a * a > k * k * R * R:  # delta'(a) > 0 (right of the turning point), without a sqrt
        # the common case, a warm start from the previous step: two Halley steps with no test between them (the
        # tests and branches of the general loop below cost three times the arithmetic), then the loop's stop rule;
        # a start that needs more than two steps, or is too far for Halley's (f f'' >= f'^2 / 2), goes on below
        sq = math.sqrt(a)
        s2, f, fp, fpp = _jkr_f(sq, inv_r, k, delta)
        if f * fpp < 0.5 * fp * fp:
            step, _ = _halley_step(sq, inv_r, f, fp, fpp)
            sq -= step
            s2, f, fp, fpp = _jkr_f(sq, inv_r, k, delta)
            step, done = _halley_step(sq, inv_r, f, fp, fpp)
            sq -= step
            if fp > 0.0 and done:
                return sq
            a = sq * sq if sq > 0.0 else -1.0  # go on from the better point (or start cold)
    # a warm start is usable where delta'(a) > 0 (right of the turning point); else start right of the root:
    # f(sqrt(R d+) + 2 (kR)^(2/3)) >= 0 by construction
    if not (a > 0.0 and 16.0 * a * a * a > k * k * R * R):  # delta'(a) > 0, without a sqrt
        c = np.cbrt(k * R)
        a = math.sqrt(R * max(delta, 0.0)) + 2.0 * c * c
    sq = math.sqrt(a)
    for _ in range(60):
        s2, f, fp, fpp = _jkr_f(sq, inv_r, k, delta)
        if fp <= 0.0:
            # below the turning point (only through round-off): restart from the right
            c = np.cbrt(k * R)
            sq = math.sqrt(math.sqrt(R * max(delta, 0.0)) + 2.0 * c * c)
            continue
        if f * fpp < fp * fp:
            step, done = _halley_step(sq, inv_r, f, fp, fpp)
            sq -= step
            if done:
                break
        else:
            step = f / fp
            sq -= step
            # |e_next| / s = 6 s^2 h^2 / (R f' s) <= 1e-16, without dividing
            if 6.0 * s2 * step * step * inv_r <= 1e-16 * fp * sq:
                break
    return sq


@njit(cache=True, inline="always")
def normal_law(model, delta, R, E, g, a_warm, touched):
    """Normal contact state: ``(active, a, F_elastic, F_repulsive, touched)``.

    F_elastic = 4E a^3/(3R) - 4 sqrt(pi g E a^3) (positive = repulsive); F_repulsive is its first term.
    ``touched`` (0/1) is the hysteretic model's memory of a first touch; other models return 1 while active.
    """
    return normal_law_k(model, delta, R, E, g, jkr_k(g, E), a_warm, touched)


@njit(cache=True, inline="always")
def normal_law_k(model, delta, R, E, g, k, a_warm, touched):
    """normal_law with the material pair's k = sqrt(4 pi g / E*) given (a per-pair constant)."""
    if model == 1 or g <= 0.0:
        if delta <= 0.0:
            return False, 0.0, 0.0, 0.0, 0
        a = math.sqrt(R * delta)
        f = 4.0 * E * a * a * a / (3.0 * R)
        return True, a, f, f, 1
    if model == 2:
        if touched == 0 and delta < 0.0:
            return False, 0.0, 0.0, 0.0, 0
        # the cut-offs lie at negative overlap: only compute them there
        if delta < 0.0 and delta <= jkr_delta_min(R, E, g):
            return False, 0.0, 0.0, 0.0, 0
    else:
        if delta < 0.0 and delta < jkr_delta_c(R, E, g):
            return False, 0.0, 0.0, 0.0, 0
    inv_r = 1.0 / R
    sq = jkr_sqrt_radius_inv(delta, R, inv_r, k, a_warm)
    a = sq * sq
    frep = (4.0 / 3.0) * E * a * a * a * inv_r
    # 4 sqrt(pi g E a^3) = 2 k E s^3 with s = sqrt(a)
    return True, a, frep - 2.0 * k * E * a * sq, frep, 1


@njit(cache=True, inline="always")
def coulomb_normal(flimit, f_el, f_rep, R, g):
    """The normal force that sets the Coulomb limit and the rolling torque (>= 0)."""
    if flimit == 0:
        return f_rep
    if flimit == 1:
        return abs(f_el + 6.0 * PI * g * R)
    return max(f_el, 0.0)


@njit(cache=True, inline="always")
def contact_force(model, flimit, dt, n0, n1, n2, delta, vr0, vr1, vr2, R, m, E, G, g, beta, mu,
                  xi, k, ha, hf):
    """Force on body i of one contact; updates the history row k of (xi, ha, hf) in place (contact_force_k)."""
    return contact_force_k(model, flimit, dt, n0, n1, n2, delta, vr0, vr1, vr2, R, m, E, G, g, beta, mu,
                           jkr_k(g, E), shear_ratio(G, E), xi, k, ha, hf)


@njit(cache=True, inline="always")
def contact_force_k(model, flimit, dt, n0, n1, n2, delta, vr0, vr1, vr2, R, m, E, G, g, beta, mu, kj, rt,
                    xi, k, ha, hf):
    """Force on body i of one contact; updates the history row k of (xi, ha, hf) in place.

    kj = sqrt(4 pi g / E*) and rt = sqrt(4 G*/E*) are constants of the material pair (``pair_table``):
    passing them saves two square roots and a division per contact.

    n: unit normal pointing from the other surface to i; delta: overlap; vr: velocity of i's contact point minus
    the other's; R, m: effective radius and mass; E, G: E*, G*; g: surface energy; beta from e; mu: sliding
    friction. Returns ``(fx, fy, fz, F_N, active)`` with F_N the Coulomb/rolling normal force.
    Damping -2 sqrt(5/6) beta sqrt(S m) v with S_n = 2 E a, S_t = 8 G a (no clamp of the total normal force).
    Tangential: incremental spring kept in the current tangent plane (rotated, magnitude kept), capped at
    mu F_N with the spring recomputed from the capped force.
    """
    active, a, f_el, f_rep, touched = normal_law_k(model, delta, R, E, g, kj, ha[k], hf[k])
    if not active:
        xi[k, 0] = 0.0
        xi[k, 1] = 0.0
        xi[k, 2] = 0.0
        ha[k] = 0.0
        hf[k] = 0
        return 0.0, 0.0, 0.0, 0.0, False
    ha[k] = a
    hf[k] = touched
    vn = vr0 * n0 + vr1 * n1 + vr2 * n2
    sn = 2.0 * E * a
    st = 8.0 * G * a
    eta_n = -DAMP * beta * math.sqrt(sn * m)
    eta_t = eta_n * rt  # sqrt(8 G a m) = sqrt(2 E a m) sqrt(4 G/E)
    fn = f_el - eta_n * vn
    vt0 = vr0 - vn * n0
    vt1 = vr1 - vn * n1
    vt2 = vr2 - vn * n2
    # rotate the stored spring into the current tangent plane, keeping its length
    x0 = xi[k, 0]
    x1 = xi[k, 1]
    x2 = xi[k, 2]
    old2 = x0 * x0 + x1 * x1 + x2 * x2
    if old2 > 0.0:
        xn = x0 * n0 + x1 * n1 + x2 * n2
        x0 -= xn * n0
        x1 -= xn * n1
        x2 -= xn * n2
        rho = xn * xn / old2  # the squared sine of the spring's tilt out of the tangent plane: new2 = old2 (1 - rho)
        if rho < 1e-4:
            # a step turns the plane by ~omega dt: 1/sqrt(1 - rho) by its series (error 35/128 rho^4 < 3e-17), no sqrt
            s = 1.0 + rho * (0.5 + rho * (0.375 + rho * 0.3125))
        else:
            new2 = x0 * x0 + x1 * x1 + x2 * x2
            # a spring (almost) along the normal has no tangential direction left to keep: drop it
            s = math.sqrt(old2 / new2) if new2 > 1e-12 * old2 else 0.0
        x0 *= s
        x1 *= s
        x2 *= s
    x0 += vt0 * dt
    x1 += vt1 * dt
    x2 += vt2 * dt
    ft0 = -st * x0 - eta_t * vt0
    ft1 = -st * x1 - eta_t * vt1
    ft2 = -st * x2 - eta_t * vt2
    fN = coulomb_normal(flimit, f_el, f_rep, R, g)
    cap = mu * fN
    ftm2 = ft0 * ft0 + ft1 * ft1 + ft2 * ft2
    if ftm2 > cap * cap:
        if ftm2 > 0.0:
            s = cap / math.sqrt(ftm2)
            ft0 *= s
            ft1 *= s
            ft2 *= s
        if st > 0.0:
            x0 = -(ft0 + eta_t * vt0) / st
            x1 = -(ft1 + eta_t * vt1) / st
            x2 = -(ft2 + eta_t * vt2) / st
    xi[k, 0] = x0
    xi[k, 1] = x1
    xi[k, 2] = x2
    return fn * n0 + ft0, fn * n1 + ft1, fn * n2 + ft2, fN, True


# columns of the per-material-pair table (pair_table)
MT_E, MT_G, MT_GAMMA, MT_BETA, MT_MU, MT_KJ, MT_RT, MT_MUR = 0, 1, 2, 3, 4, 5, 6, 7


@njit(cache=True)
def pair_table(Es, Gs, gam, beta, mu, mur):
    """The constants of each material pair in one (nmat, nmat, 8) table, so that a contact computes one index,
    not eight: E*, G*, gamma, beta, mu, kj = sqrt(4 pi gamma/E*) (JKR), rt = sqrt(4 G*/E*) (tangential/normal
    damping), mu_r (columns MT_*)."""
    nm = Es.shape[0]
    mt = np.empty((nm, nm, 8))
    for a in range(nm):
        for b in range(nm):
            mt[a, b, MT_E] = Es[a, b]
            mt[a, b, MT_G] = Gs[a, b]
            mt[a, b, MT_GAMMA] = gam[a, b]
            mt[a, b, MT_BETA] = beta[a, b]
            mt[a, b, MT_MU] = mu[a, b]
            mt[a, b, MT_KJ] = jkr_k(gam[a, b], Es[a, b])
            mt[a, b, MT_RT] = shear_ratio(Gs[a, b], Es[a, b])
            mt[a, b, MT_MUR] = mur[a, b]
    return mt
