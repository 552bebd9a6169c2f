//! Reference data embedded from `tests/data/` (sources in `tests/data/SOURCES.md`).

/// Parses a two-or-more-column CSV with one header line into columns.
pub fn columns(csv: &str) -> Vec<Vec<f64>> {
    let mut cols: Vec<Vec<f64>> = Vec::new();
    for line in csv.lines().skip(1).filter(|l| !l.trim().is_empty()) {
        let vals: Vec<f64> = line.split(',').filter_map(|v| v.trim().parse().ok()).collect();
        if cols.is_empty() {
            cols = vec![Vec::new(); vals.len()];
        }
        for (c, v) in cols.iter_mut().zip(vals) {
            c.push(v);
        }
    }
    cols
}

/// [Martin 1952], n² = 2, a = 2.25 in: T = t√(2g/a), Z = x/a.
pub const MARTIN_MOYCE_A225: &str =
    include_str!("../../../tests/data/dambreak2d_martin_moyce_1952_n2_a2.25in_front.csv");
/// [Martin 1952], n² = 2, a = 1.125 in.
pub const MARTIN_MOYCE_A1125: &str =
    include_str!("../../../tests/data/dambreak2d_martin_moyce_1952_n2_a1.125in_front.csv");
/// [Koshizuka 1996] experiment: T = t√(2g/L), Z = x/L.
pub const KOSHIZUKA_OKA_EXP: &str = include_str!("../../../tests/data/dambreak2d_koshizuka_oka_1996_exp_front.csv");
/// [Koshizuka 1996] MPS computation (same paper; numerical).
pub const KOSHIZUKA_OKA_MPS: &str = include_str!("../../../tests/data/dambreak2d_koshizuka_oka_1996_mps_front.csv");
/// [Lobovsky 2014], H = 300 mm, far-wall sensor at z = 30 mm: t√(g/H), p/(ρgH).
pub const LOBOVSKY_Z30: &str = include_str!("../../../tests/data/dambreak3d_lobovsky_2014_H300_exp_pressure_z30mm.csv");
/// [Lobovsky 2014], sensor at z = 80 mm.
pub const LOBOVSKY_Z80: &str = include_str!("../../../tests/data/dambreak3d_lobovsky_2014_H300_exp_pressure_z80mm.csv");
/// TrixiParticles' own WCSPH run at Δx = H/400 of the quasi-2D dam break of [Marrone 2011]
/// (H = 0.6 m): t (s), the largest x of the fluid (m), far-wall pressures P1–P4 (Pa).
pub const TRIXI_H400: &str = include_str!("../../../tests/data/dambreak2d_trixiparticles_wcsph_H400_reference.csv");
/// Exact kernel moments (analytic).
pub const KERNEL_MOMENTS: &str = include_str!("../../../tests/data/sph_kernel_moments.csv");

/// The exact `(∫W dV, ∫x²W dV / R²)` of the cubic spline with support `R` from the moments table.
pub fn cubic_kernel_moments() -> (f64, f64) {
    for line in KERNEL_MOMENTS.lines() {
        if line.starts_with("cubic_3d_support_h_coef8") {
            let f: Vec<&str> = line.rsplitn(4, ',').collect();
            // last three fields: W0·h^d, ∫x²W/h², ∫W  (reversed by rsplitn)
            return (
                f[2].parse().expect("moments table"),
                f[1].parse().expect("moments table"),
            );
        }
    }
    panic!("cubic kernel row missing from the embedded moments table")
}

/// Yade's capillary regression values (model, R1, R2, R_harmonic, γ, θ°, V, separation, F_yade, F_reimplemented).
pub const CAPILLARY_YADE: &str = include_str!("../../../tests/data/capillary_yade_regression_values.csv");

#[cfg(test)]
mod tests {
    #[test]
    fn tables_parse() {
        assert_eq!(super::cubic_kernel_moments(), (1.0, 0.075));
        let c = super::columns(super::LOBOVSKY_Z80);
        assert_eq!(c.len(), 2);
        assert!(c[0].len() > 50);
    }
}
