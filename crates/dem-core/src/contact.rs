//! Normal and tangential contact laws between two grains.

use nalgebra::Vector3;
use std::f64::consts::PI;

/// `R* = r1 r2 / (r1 + r2)`, m (a wall: `r2 → ∞`, pass `f64::INFINITY`).
pub fn effective_radius(r1: f64, r2: f64) -> f64 {
    if r2.is_infinite() { r1 } else { r1 * r2 / (r1 + r2) }
}

/// `m* = m1 m2 / (m1 + m2)`, kg (a fixed wall: `m2 = ∞`).
pub fn effective_mass(m1: f64, m2: f64) -> f64 {
    if m2.is_infinite() { m1 } else { m1 * m2 / (m1 + m2) }
}

/// `E* = 1 / ((1 − ν1²)/E1 + (1 − ν2²)/E2)`, Pa.
pub fn effective_modulus(e1: f64, nu1: f64, e2: f64, nu2: f64) -> f64 {
    1.0 / ((1.0 - nu1 * nu1) / e1 + (1.0 - nu2 * nu2) / e2)
}

/// Hertz normal force `4/3 E* √R* δ^{3/2}` (N, repulsive, 0 without overlap `δ` (m)).
pub fn hertz_normal_force(overlap: f64, effective_radius: f64, effective_modulus: f64) -> f64 {
    if overlap <= 0.0 {
        0.0
    } else {
        4.0 / 3.0 * effective_modulus * effective_radius.sqrt() * overlap.powf(1.5)
    }
}

/// Hertz tangent stiffness `dF/dδ = 2 E* √(R* δ)`, N/m.
pub fn hertz_stiffness(overlap: f64, effective_radius: f64, effective_modulus: f64) -> f64 {
    2.0 * effective_modulus * (effective_radius * overlap.max(0.0)).sqrt()
}

/// The paper's linear normal stiffness ([Hentz 2004]) `K_N = E · 2 r1 r2 / (r1 + r2)`
/// (`E·r` for equal radii, as the authors' code), N/m.
pub fn linear_stiffness(youngs_modulus: f64, r1: f64, r2: f64) -> f64 {
    youngs_modulus * 2.0 * effective_radius(r1, r2)
}

/// Linear normal force `K_N δ` (N, 0 without overlap).
pub fn linear_normal_force(overlap: f64, stiffness: f64) -> f64 {
    if overlap <= 0.0 { 0.0 } else { stiffness * overlap }
}

/// Damping ratio of a linear spring–dashpot with restitution `e ∈ (0, 1]`:
/// `ζ = −ln e / √(π² + ln² e)` (exact for the linear law).
pub fn damping_ratio(restitution: f64) -> f64 {
    let l = restitution.ln();
    -l / (PI * PI + l * l).sqrt()
}

/// Linear dashpot coefficient `c_n = 2 ζ √(m* K_N)` for damping ratio `ζ`, N s/m.
pub fn linear_damping(damping_ratio: f64, effective_mass: f64, stiffness: f64) -> f64 {
    2.0 * damping_ratio * (effective_mass * stiffness).sqrt()
}

/// Hertz dashpot coefficient ([Tsuji 1992] as in LIGGGHTS) for damping ratio `ζ`:
/// `c_n = 2 √(5/6) ζ √(m* k_n(δ))` with `k_n(δ) = 2E*√(R*δ)`, N s/m.
pub fn hertz_damping(damping_ratio: f64, effective_mass: f64, stiffness_at_overlap: f64) -> f64 {
    2.0 * (5.0f64 / 6.0).sqrt() * damping_ratio * (effective_mass * stiffness_at_overlap).sqrt()
}

/// Which elastic law a restitution calibration is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Law {
    /// `F = k δ` with a constant dashpot.
    Linear,
    /// `F = K δ^{3/2}` with Tsuji's dashpot `∝ δ^{1/4}`.
    Hertz,
}

/// Restitution of a head-on impact with damping ratio `ζ` when the normal force may not pull
/// (`F_n = max(0, F_elastic − c_n δ̇)`, ERRATA 10: no artificial cohesion). The contact ends
/// when the force reaches zero; `e` depends on `ζ` only (both laws are scale-free), so it is
/// integrated once in dimensionless form (m* = 1, stiffness 1, approach speed 1; RK4,
/// Δτ = 2e-4, end interpolated within the step).
pub fn restitution_without_tension(law: Law, damping_ratio: f64) -> f64 {
    let z = damping_ratio;
    let force = |x: f64, v: f64| match law {
        Law::Linear => x + 2.0 * z * v,
        // k(δ) = 1.5 δ^{1/2} for F = δ^{3/2}: c = 2√(5/6) ζ √(1.5) δ^{1/4} = √5 ζ δ^{1/4}
        Law::Hertz => {
            let xp = x.max(0.0);
            xp * xp.sqrt() + 5f64.sqrt() * z * xp.sqrt().sqrt() * v
        }
    };
    let acc = |x: f64, v: f64| -force(x, v).max(0.0);
    let (mut x, mut v) = (0.0f64, 1.0f64);
    let dt = 2e-4;
    for _ in 0..2_000_000 {
        let (k1x, k1v) = (v, acc(x, v));
        let (k2x, k2v) = (v + 0.5 * dt * k1v, acc(x + 0.5 * dt * k1x, v + 0.5 * dt * k1v));
        let (k3x, k3v) = (v + 0.5 * dt * k2v, acc(x + 0.5 * dt * k2x, v + 0.5 * dt * k2v));
        let (k4x, k4v) = (v + dt * k3v, acc(x + dt * k3x, v + dt * k3v));
        let (f0, v0) = (force(x, v), v);
        x += dt / 6.0 * (k1x + 2.0 * k2x + 2.0 * k3x + k4x);
        v += dt / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v);
        let f1 = force(x, v);
        if v < 0.0 && (f1 <= 0.0 || x <= 0.0) {
            // interpolate the exit speed at the zero of the force (or of the overlap)
            let s = if f0 > f1 { (f0 / (f0 - f1)).clamp(0.0, 1.0) } else { 1.0 };
            return -(v0 + s * (v - v0));
        }
    }
    -v
}

/// The damping ratio that gives restitution `e ∈ (0, 1]` without tension (inverse of
/// [`restitution_without_tension`], by bisection; `e(ζ)` decreases monotonically).
pub fn damping_ratio_without_tension(law: Law, restitution: f64) -> f64 {
    if restitution >= 1.0 {
        return 0.0;
    }
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    while restitution_without_tension(law, hi) > restitution && hi < 1e3 {
        hi *= 2.0;
    }
    for _ in 0..50 {
        let mid = 0.5 * (lo + hi);
        if restitution_without_tension(law, mid) > restitution {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi - lo < 1e-10 * hi {
            break;
        }
    }
    0.5 * (lo + hi)
}

/// Tangential part of a relative velocity, `v − (v·n̂) n̂` (ERRATA 9), for a unit normal `n̂`.
pub fn tangential_velocity(v_rel: &Vector3<f64>, normal: &Vector3<f64>) -> Vector3<f64> {
    v_rel - normal * v_rel.dot(normal)
}

/// Relative velocity at the contact point of two spheres (m/s), `v_i − v_j − (r_i ω_i + r_j ω_j) × n̂`,
/// with `n̂` the unit normal from `j` to `i` and `spin = r_i ω_i + r_j ω_j` (m/s). Swapping the
/// grains (`n̂ → −n̂`, `v_i − v_j → v_j − v_i`, same `spin`) flips its sign exactly.
pub fn contact_point_velocity(v_rel: &Vector3<f64>, spin: &Vector3<f64>, normal: &Vector3<f64>) -> Vector3<f64> {
    v_rel - spin.cross(normal)
}

/// Rolling stiffness of the elastic–plastic rolling spring ([Ai 2011], model C):
/// `k_r = 2.25 k_n μ_r² R*²` (N m/rad), from the normal stiffness `k_n` (N/m), the rolling
/// friction `μ_r` and the effective radius `R*` (m).
pub fn rolling_stiffness(normal_stiffness: f64, rolling_friction: f64, effective_radius: f64) -> f64 {
    2.25 * normal_stiffness * (rolling_friction * effective_radius).powi(2)
}

/// Largest rolling torque `μ_r R* |F_n|` (N m) (same model: the plastic limit of the rolling spring).
pub fn rolling_torque_limit(rolling_friction: f64, effective_radius: f64, normal_force: f64) -> f64 {
    rolling_friction * effective_radius * normal_force.abs()
}

/// The Coulomb cap: `f_t` scaled down to `|F_n| tan φ` when it exceeds it (N).
pub fn coulomb_cap(tangential: &Vector3<f64>, normal_force: f64, tan_friction: f64) -> Vector3<f64> {
    let limit = normal_force.abs() * tan_friction;
    let n = tangential.norm();
    if n > limit && n > 0.0 {
        tangential * (limit / n)
    } else {
        *tangential
    }
}

/// Analytic elastic Hertz impact at relative speed `v` (m/s): `(δ_max, F_max, t_c)`,
/// `δ_max = (15 m* v² / (16 E* √R*))^{2/5}`, `F_max = 4/3 E* √R* δ_max^{3/2}`,
/// `t_c = 2.9432 δ_max / v` ([Johnson 1985]).
pub fn hertz_impact(speed: f64, effective_mass: f64, effective_radius: f64, effective_modulus: f64) -> (f64, f64, f64) {
    let d = (15.0 * effective_mass * speed * speed / (16.0 * effective_modulus * effective_radius.sqrt())).powf(0.4);
    (
        d,
        hertz_normal_force(d, effective_radius, effective_modulus),
        2.9432 * d / speed,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// [Chung 2011] tests 1–2 (tests/data/dem_hertz_chung_ooi_analytic.csv; F_max of the
    /// limestone and magnesium cases matches Kratos' 7108 N and 7233 N).
    #[test]
    fn chung_ooi_analytic_values() {
        // (E, ν, ρ, R, v, wall?) → (δ_max, F_max, t_c)
        let cases = [
            (
                48e9,
                0.2,
                2800.0,
                0.01,
                20.0,
                false,
                2.741127e-04,
                1.069689e+04,
                4.033843e-05,
            ),
            (
                20e9,
                0.25,
                2500.0,
                0.01,
                20.0,
                false,
                3.683040e-04,
                7.108241e+03,
                5.419962e-05,
            ),
            (
                70e9,
                0.3,
                2699.0,
                0.1,
                0.2,
                true,
                4.971718e-05,
                1.136986e+04,
                7.316380e-04,
            ),
            (
                40e9,
                0.35,
                1800.0,
                0.1,
                0.2,
                true,
                5.212329e-05,
                7.232681e+03,
                7.670463e-04,
            ),
        ];
        for (e, nu, rho, r, v, wall, d0, f0, t0) in cases {
            let m = rho * 4.0 / 3.0 * PI * r * r * r;
            let (rs, ms, es) = if wall {
                (r, m, 1.0 / ((1.0 - nu * nu) / e)) // rigid wall
            } else {
                (
                    effective_radius(r, r),
                    effective_mass(m, m),
                    effective_modulus(e, nu, e, nu),
                )
            };
            let (d, f, t) = hertz_impact(v, ms, rs, es);
            for (a, b) in [(d, d0), (f, f0), (t, t0)] {
                assert!((a / b - 1.0).abs() < 1e-5, "{a:e} vs {b:e}");
            }
        }
    }

    proptest! {
        #[test]
        fn normal_forces_vanish_without_overlap_and_grow_with_it(a in -1e-3..1e-3f64, b in -1e-3..1e-3f64, r in 1e-4..1e-2f64, e in 1e5..1e11f64) {
            let (lo, hi) = if a < b { (a, b) } else { (b, a) };
            prop_assert!(hertz_normal_force(lo, r, e) <= hertz_normal_force(hi, r, e));
            prop_assert!(linear_normal_force(lo, e * r) <= linear_normal_force(hi, e * r));
            if hi <= 0.0 {
                prop_assert_eq!(hertz_normal_force(hi, r, e), 0.0);
                prop_assert_eq!(linear_normal_force(hi, e * r), 0.0);
            }
        }

        /// 3/2-power scaling and the stiffness is the derivative.
        #[test]
        fn hertz_scaling_and_stiffness(d in 1e-7..1e-3f64, r in 1e-4..1e-2f64, e in 1e5..1e11f64) {
            let f = hertz_normal_force(d, r, e);
            prop_assert!((hertz_normal_force(4.0 * d, r, e) / f - 8.0).abs() < 1e-9);
            let fd_step = 1e-6 * d;
            let k = (hertz_normal_force(d + fd_step, r, e) - hertz_normal_force(d - fd_step, r, e)) / (2.0 * fd_step);
            prop_assert!((k / hertz_stiffness(d, r, e) - 1.0).abs() < 1e-6);
        }

        /// Equal and opposite: the pair force on k1 along n̂ = x̂_k1k2 is minus that on k2.
        #[test]
        fn pair_forces_are_equal_and_opposite(x1 in proptest::array::uniform3(-1.0..1.0f64), x2 in proptest::array::uniform3(-1.0..1.0f64), r in 0.1..1.0f64) {
            let (a, b) = (Vector3::from(x1), Vector3::from(x2));
            let d = (a - b).norm();
            prop_assume!(d > 1e-9);
            let overlap = 2.0 * r - d;
            let f_on_1 = (a - b) / d * hertz_normal_force(overlap, r / 2.0, 1e7);
            let f_on_2 = (b - a) / d * hertz_normal_force(overlap, r / 2.0, 1e7);
            prop_assert_eq!(f_on_1, -f_on_2);
        }

        #[test]
        fn coulomb_cap_holds(t in proptest::array::uniform3(-10.0..10.0f64), fnorm in -10.0..10.0f64, phi in 0.0..1.4f64) {
            let capped = coulomb_cap(&Vector3::from(t), fnorm, phi.tan());
            prop_assert!(capped.norm() <= fnorm.abs() * phi.tan() * (1.0 + 1e-12) + 1e-12);
            // direction kept
            if capped.norm() > 0.0 { prop_assert!(capped.dot(&Vector3::from(t)) > 0.0); }
        }

        /// The contact-point velocity of (j, i) is minus that of (i, j), to the bit.
        #[test]
        fn contact_point_velocity_is_antisymmetric(v in proptest::array::uniform3(-10.0..10.0f64), s in proptest::array::uniform3(-10.0..10.0f64), n in proptest::array::uniform3(-1.0..1.0f64)) {
            let (v, s, n) = (Vector3::from(v), Vector3::from(s), Vector3::from(n));
            prop_assert_eq!(contact_point_velocity(&v, &s, &n), -contact_point_velocity(&-v, &s, &-n));
        }

        /// Rolling without slip: a relative velocity `v = spin × n̂` leaves the contact point at rest.
        #[test]
        fn pure_rolling_has_no_slip(s in proptest::array::uniform3(-10.0..10.0f64), n in proptest::array::uniform3(-1.0..1.0f64)) {
            let (s, n) = (Vector3::from(s), Vector3::from(n));
            let v = s.cross(&n);
            prop_assert!(contact_point_velocity(&v, &s, &n).norm() <= 1e-12 * (1.0 + v.norm()));
        }

        /// The rolling spring's capped torque never exceeds μ_r R* |F_n|, and the stiffness
        /// scales with μ_r² and R*².
        #[test]
        fn rolling_torque_is_capped(theta in proptest::array::uniform3(-1.0..1.0f64), kn in 1.0..1e6f64, mu in 0.0..1.0f64, r in 1e-4..1e-2f64, fnorm in 0.0..10.0f64) {
            let k = rolling_stiffness(kn, mu, r);
            prop_assert!((rolling_stiffness(kn, 2.0 * mu, 2.0 * r) - 16.0 * k).abs() <= 1e-9 * k.max(1e-300));
            let limit = rolling_torque_limit(mu, r, fnorm);
            let m = coulomb_cap(&(-Vector3::from(theta) * k), limit, 1.0);
            prop_assert!(m.norm() <= limit * (1.0 + 1e-12) + 1e-300);
        }

        #[test]
        fn tangential_velocity_is_orthogonal(v in proptest::array::uniform3(-10.0..10.0f64), n in proptest::array::uniform3(-1.0..1.0f64)) {
            let n = Vector3::from(n);
            prop_assume!(n.norm() > 1e-3);
            let n = n.normalize();
            let vt = tangential_velocity(&Vector3::from(v), &n);
            prop_assert!(vt.dot(&n).abs() < 1e-12 * (1.0 + Vector3::from(v).norm()));
        }

        /// The damping ratio lies in [0, 1) (under-damped) for every restitution in (0, 1].
        #[test]
        fn damping_ratio_in_range(e in 0.01..1.0f64) {
            let z = damping_ratio(e);
            prop_assert!((0.0..1.0).contains(&z));
        }
    }

    /// Without tension the exact linear relation no longer holds: ζ(e = 0.5) from the analytic
    /// formula gives e ≈ 0.57 (the dashpot's pull at the end is cut), and the calibration
    /// restores e; the undamped case is elastic for both laws.
    #[test]
    fn no_tension_calibration_round_trips() {
        for law in [Law::Linear, Law::Hertz] {
            assert!((restitution_without_tension(law, 0.0) - 1.0).abs() < 1e-6);
            for e in [0.1, 0.3, 0.5, 0.9] {
                let z = damping_ratio_without_tension(law, e);
                assert!(
                    (restitution_without_tension(law, z) - e).abs() < 1e-6,
                    "{law:?} e = {e}"
                );
                // cutting the pull removes dissipation: more damping is needed than the analytic ζ
                if law == Law::Linear {
                    assert!(z > damping_ratio(e), "e = {e}: {z}");
                }
            }
        }
        // Analytic check: critically damped (ζ = 1), x = τ e^{−τ}; the force x + 2ẋ vanishes at
        // τ = 2, where ẋ = −e^{−2}.
        assert!((restitution_without_tension(Law::Linear, 1.0) - (-2.0f64).exp()).abs() < 1e-5);
    }

    #[test]
    fn damping_ratio_table() {
        // e_n = 0.1, 0.2, 0.3 → ζ = 0.591155, 0.455950, 0.357857 (tests/data/dem_linear_spring_dashpot_relations.csv)
        for (e, z) in [(0.1, 0.591155), (0.2, 0.455950), (0.3, 0.357857)] {
            assert!((damping_ratio(e) - z).abs() < 1e-6);
        }
        assert_eq!(damping_ratio(1.0), 0.0);
    }

    /// Integrating a linear spring–dashpot impact with the damping from `e` gives back `e`.
    #[test]
    fn linear_restitution_is_recovered_by_integration() {
        for e in [0.3, 0.6, 0.9] {
            let (m, k) = (1e-3, 1e4);
            let c = linear_damping(damping_ratio(e), m, k);
            let (mut x, mut v) = (0.0f64, -1.0f64); // x = gap (negative = overlap)
            let dt = 1e-4 * (m / k).sqrt();
            loop {
                let overlap = -x;
                let f = if overlap > 0.0 { k * overlap - c * v } else { 0.0 };
                v += f / m * dt;
                x += v * dt;
                if x > 0.0 && v > 0.0 {
                    break;
                }
            }
            assert!((v - e).abs() < 2e-3, "e = {e}: measured {v}");
        }
    }
}
