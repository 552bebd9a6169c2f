//! The [Akinci 2013] adhesion spline (their eq. 7; paper §4.3).

use loam_base::Real;

/// The spline's scale `0.007 / h^3.25` (m^-3.25) for the support radius `h` (m).
#[inline]
pub fn adhesion_spline_scale(support_radius: Real) -> Real {
    0.007 / support_radius.powf(3.25)
}

/// `A(r) = 0.007 / h^3.25 · (−4r²/h + 6r − 2h)^{1/4}` for `h/2 < r ≤ h`, else 0, in m⁻³, with `h`
/// the kernel support radius (m) and `r` the particle distance (m). Non-negative; zero at both
/// ends of its support, largest at `r = 3h/4`.
#[inline]
pub fn adhesion_spline(r: Real, support_radius: Real) -> Real {
    let h = support_radius;
    if 2.0 * r > h && r <= h {
        let inner = -4.0 * r * r / h + 6.0 * r - 2.0 * h;
        // `inner` ≥ 0 on (h/2, h] analytically; round-off can make it −0 at the ends.
        adhesion_spline_scale(h) * inner.max(0.0).powf(0.25)
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn peak_at_three_quarters_of_the_support() {
        let h = 0.004;
        let peak = adhesion_spline(0.75 * h, h);
        // −4(9/16)h + 6(3/4)h − 2h = h/4
        assert!((peak - 0.007 / h.powf(3.25) * (0.25 * h).powf(0.25)).abs() < 1e-12 * peak);
        for k in 1..100 {
            let r = h * (0.5 + 0.5 * k as f64 / 100.0);
            assert!(adhesion_spline(r, h) <= peak * (1.0 + 1e-12));
        }
        assert_eq!(adhesion_spline(0.5 * h, h), 0.0);
        assert!(adhesion_spline(h, h).abs() < 1e-9 * peak);
    }

    proptest! {
        /// Zero outside (h/2, h], non-negative and finite inside.
        #[test]
        fn zero_outside_non_negative_inside(h in 1e-4..1.0f64, q in -1.0..3.0f64) {
            let r = q * h;
            let a = adhesion_spline(r, h);
            prop_assert!(a.is_finite() && a >= 0.0);
            if !(2.0 * r > h && r <= h) {
                prop_assert_eq!(a, 0.0);
            } else if q > 0.51 && q < 0.99 {
                prop_assert!(a > 0.0);
            }
        }
    }
}
