//! Tait equation of state ([Becker 2007], eq. 7; [Monaghan 1994]):
//! `p = B ((ρ/ρ0)^γ − 1)` with `B = ρ0 c² / γ` (Pa), `γ = 7`.

use loam_base::Real;

/// The Tait stiffness `B = ρ0 c² / γ`, Pa, for rest density `ρ0` (kg/m³), speed of sound `c`
/// (m/s) and exponent `γ`. With this choice the speed of sound at rest is `c`.
pub fn tait_stiffness(rest_density: Real, speed_of_sound: Real, exponent: i32) -> Real {
    rest_density * speed_of_sound * speed_of_sound / exponent as Real
}

/// Tait pressure `B((ρ/ρ0)^γ − 1)`, Pa. Negative values (tension, under-dense particles at a
/// free surface) are multiplied by `negative_scale` in `[0, 1]`; loam's default 0 clamps them, which
/// avoids the tensile instability at free surfaces (as SPlisHSPlasH's WCSPH does).
#[inline]
pub fn tait_pressure(density: Real, rest_density: Real, stiffness: Real, exponent: i32, negative_scale: Real) -> Real {
    let p = stiffness * ((density / rest_density).powi(exponent) - 1.0);
    if p < 0.0 { p * negative_scale } else { p }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn zero_at_rest_and_monotone(rho0 in 100.0..3000.0f64, c in 1.0..200.0f64, a in 0.5..1.5f64, b in 0.5..1.5f64) {
            let k = tait_stiffness(rho0, c, 7);
            prop_assert_eq!(tait_pressure(rho0, rho0, k, 7, 1.0), 0.0);
            let (lo, hi) = if a < b { (a, b) } else { (b, a) };
            prop_assert!(tait_pressure(lo * rho0, rho0, k, 7, 1.0) <= tait_pressure(hi * rho0, rho0, k, 7, 1.0));
            prop_assert!(tait_pressure(lo * rho0, rho0, k, 7, 0.0) >= 0.0);
        }

        #[test]
        fn sound_speed_at_rest_is_c(rho0 in 100.0..3000.0f64, c in 1.0..200.0f64) {
            // c² = dp/dρ at ρ0 (central difference).
            let k = tait_stiffness(rho0, c, 7);
            let e = 1e-6 * rho0;
            let dpdrho = (tait_pressure(rho0 + e, rho0, k, 7, 1.0) - tait_pressure(rho0 - e, rho0, k, 7, 1.0)) / (2.0 * e);
            prop_assert!((dpdrho.sqrt() - c).abs() <= 1e-5 * c);
        }
    }
}
