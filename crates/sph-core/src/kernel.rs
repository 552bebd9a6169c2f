//! The cubic spline kernel in its compact-support form ([Monaghan 1992]; the normalisation used
//! by SPlisHSPlasH): with `q = r / R` and support radius `R`,
//!
//! `W(r) = 8/(π R³) · { 6q³ − 6q² + 1  for 0 ≤ q ≤ ½;  2(1 − q)³  for ½ < q ≤ 1;  0 otherwise }`
//!
//! in 1/m³. loam uses `R = 4 r_p` with `r_p` the particle radius (paper §4.4: "we chose the SPH
//! smoothing length h as 4r"); particles are spaced `2 r_p`, so `R / Δx = 2` (about 33
//! neighbours in 3D). The smoothing length in the M4 convention (support `2h`) is `R / 2`.

use loam_base::{Real, Vec3};

/// Cubic spline kernel with a given support radius.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CubicSpline {
    support_radius: Real,
    /// `8 / (π R³)`, 1/m³.
    normalisation: Real,
    /// `W(0)`, 1/m³.
    value_at_zero: Real,
}

impl CubicSpline {
    /// Kernel with support radius `support_radius` (m, > 0).
    pub fn new(support_radius: Real) -> Self {
        let normalisation = 8.0 / (std::f64::consts::PI * support_radius.powi(3));
        CubicSpline {
            support_radius,
            normalisation,
            value_at_zero: normalisation,
        }
    }

    /// Kernel for particles of radius `particle_radius` (m): support radius `4 r_p` (paper §4.4).
    pub fn for_particle_radius(particle_radius: Real) -> Self {
        Self::new(4.0 * particle_radius)
    }

    /// Support radius `R`, m.
    pub fn support_radius(&self) -> Real {
        self.support_radius
    }

    /// Smoothing length `R / 2` (M4 convention), m.
    pub fn smoothing_length(&self) -> Real {
        0.5 * self.support_radius
    }

    /// `W(0)`, 1/m³.
    pub fn value_at_zero(&self) -> Real {
        self.value_at_zero
    }

    /// `W(r)`, 1/m³.
    #[inline]
    pub fn value(&self, r: Real) -> Real {
        self.value_at_q(r / self.support_radius)
    }

    /// `W` at `q = r / R`, 1/m³.
    #[inline]
    fn value_at_q(&self, q: Real) -> Real {
        if q <= 0.5 {
            self.normalisation * (6.0 * q * q * (q - 1.0) + 1.0)
        } else if q <= 1.0 {
            let s = 1.0 - q;
            self.normalisation * 2.0 * s * s * s
        } else {
            0.0
        }
    }

    /// `dW/dr`, 1/m⁴ (non-positive).
    #[inline]
    pub fn derivative(&self, r: Real) -> Real {
        self.derivative_at_q(r / self.support_radius)
    }

    /// `dW/dr` at `q = r / R`, 1/m⁴.
    #[inline]
    fn derivative_at_q(&self, q: Real) -> Real {
        let scale = self.normalisation / self.support_radius;
        if q <= 0.5 {
            scale * q * (18.0 * q - 12.0)
        } else if q <= 1.0 {
            let s = 1.0 - q;
            -6.0 * scale * s * s
        } else {
            0.0
        }
    }

    /// `∇_i W(x_i − x_j)` for `d = x_i − x_j` with `|d|² = r2`, 1/m⁴. Zero at `d = 0`
    /// (coincident particles exert no pressure force on each other, rather than NaN).
    #[inline]
    pub fn gradient(&self, d: &Vec3, r2: Real) -> Vec3 {
        if r2 <= 0.0 {
            return Vec3::zeros();
        }
        let r = r2.sqrt();
        d * (self.derivative(r) / r)
    }

    /// `(W(r), ∇_i W(x_i − x_j))` for `d = x_i − x_j` with `|d|² = r2` (1/m³, 1/m⁴): what
    /// [`CubicSpline::value`] of `√r2` and [`CubicSpline::gradient`] give, bit for bit, from one
    /// square root and one `q` (for loops that need both, such as the neighbour-list build).
    #[inline]
    pub fn value_and_gradient(&self, d: &Vec3, r2: Real) -> (Real, Vec3) {
        let r = r2.sqrt();
        let q = r / self.support_radius;
        let value = self.value_at_q(q);
        if r2 <= 0.0 {
            return (value, Vec3::zeros());
        }
        (value, d * (self.derivative_at_q(q) / r))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use proptest::prelude::*;

    /// Radial quadrature (composite Simpson) of `∫ f(r) 4π r² dr` over `[0, R]`.
    fn radial_integral(k: &CubicSpline, f: impl Fn(Real) -> Real) -> Real {
        let n = 4000;
        let h = k.support_radius() / n as Real;
        let g = |r: Real| f(r) * 4.0 * std::f64::consts::PI * r * r;
        let mut s = g(0.0) + g(k.support_radius());
        for i in 1..n {
            s += g(i as Real * h) * if i % 2 == 1 { 4.0 } else { 2.0 };
        }
        s * h / 3.0
    }

    #[test]
    fn moments_match_the_analytic_values() {
        // Reference: ∫W dV = 1 and ∫ x² W dV / R² = 3/40 with x one Cartesian component, i.e.
        // ∫ r² W dV / (3 R²) (VALIDATION §2.1, tests/data/sph_kernel_moments.csv),
        // W(0) R³ = 8/π.
        for &support in &[0.01, 0.1, 4.0] {
            let k = CubicSpline::new(support);
            assert_relative_eq!(radial_integral(&k, |r| k.value(r)), 1.0, max_relative = 1e-9);
            let m2 = radial_integral(&k, |r| r * r * k.value(r)) / (3.0 * support * support);
            assert_relative_eq!(m2, 3.0 / 40.0, max_relative = 1e-9);
            assert_relative_eq!(
                k.value_at_zero() * support.powi(3),
                8.0 / std::f64::consts::PI,
                max_relative = 1e-12
            );
        }
    }

    proptest! {
        #[test]
        fn compact_support_and_non_negative(support in 1e-3..10.0f64, q in 0.0..2.0f64) {
            let k = CubicSpline::new(support);
            let w = k.value(q * support);
            prop_assert!(w >= 0.0);
            if q > 1.0 { prop_assert_eq!(w, 0.0); prop_assert_eq!(k.derivative(q * support), 0.0); }
            prop_assert!(k.derivative(q * support) <= 0.0);
        }

        #[test]
        fn derivative_is_the_slope_of_the_value(support in 1e-2..10.0f64, q in 0.01..0.99f64) {
            let k = CubicSpline::new(support);
            let r = q * support;
            let eps = 1e-6 * support;
            let fd = (k.value(r + eps) - k.value(r - eps)) / (2.0 * eps);
            let scale = k.value_at_zero() / support;
            prop_assert!((fd - k.derivative(r)).abs() <= 1e-6 * scale);
        }

        #[test]
        fn gradient_is_antisymmetric(support in 1e-2..1.0f64, a in proptest::array::uniform3(-1.0..1.0f64), b in proptest::array::uniform3(-1.0..1.0f64)) {
            let k = CubicSpline::new(support);
            let (xa, xb) = (Vec3::from(a) * support, Vec3::from(b) * support);
            let dab = xa - xb;
            let dba = xb - xa;
            prop_assert_eq!(k.gradient(&dab, dab.norm_squared()), -k.gradient(&dba, dba.norm_squared()));
        }
    }

    proptest! {
        #[test]
        fn value_and_gradient_are_value_and_gradient(support in 1e-2..1.0f64, a in proptest::array::uniform3(-1.0..1.0f64)) {
            let k = CubicSpline::new(support);
            let d = Vec3::from(a) * support;
            let r2 = d.norm_squared();
            prop_assert_eq!(k.value_and_gradient(&d, r2), (k.value(r2.sqrt()), k.gradient(&d, r2)));
            prop_assert_eq!(k.value_and_gradient(&Vec3::zeros(), 0.0), (k.value(0.0), Vec3::zeros()));
        }
    }

    #[test]
    fn continuous_at_the_half_support() {
        let k = CubicSpline::new(1.0);
        assert_relative_eq!(k.value(0.5 - 1e-12), k.value(0.5 + 1e-12), max_relative = 1e-9);
        assert_relative_eq!(
            k.derivative(0.5 - 1e-12),
            k.derivative(0.5 + 1e-12),
            max_relative = 1e-9
        );
        assert_eq!(k.gradient(&Vec3::zeros(), 0.0), Vec3::zeros());
    }
}
