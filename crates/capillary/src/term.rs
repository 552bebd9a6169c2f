//! The capillary bridge term `"capillary.bridge"` (paper eq. 1–7 with ERRATA 1–7): an attractive
//! force between soil grains (and between grains and boundary particles, which act as grains of
//! the same radius, paper §4.4) that are closer than the rupture distance.
//!
//! For a pair with `n̂ = x̂_k1k2`, surface gap `H = |x_k1k2| − (r1 + r2)` (ERRATA 1), Derjaguin
//! radius `R` and bridge volume `V_lb`:
//!
//! `F_k1 = Γ(S) · F_Rabinovich(H; R, V_lb, θ) · n̂` for `H < d_rup(R, V_lb, θ)`, else 0,
//!
//! with `F_Rabinovich < 0` computed with `γ = 1 N/m`, so that `F_k1` points towards `k2`
//! (ERRATA 5) and `F_k2 = −F_k1` to the bit. `Γ(S)` (N/m) is the capillary coefficient of eq. 7
//! (ERRATA 7) in place of the surface tension, as in the authors' code: Table 2's γ_0 = 0.15 for
//! clay is a force scale of 2π·0.15 N/m·R. `S` is the mean saturation of the pair (from the
//! water–soil coupling fields, ERRATA 8); in a scene without water every grain has `S = 0`, `Γ = γ_0`.
//!
//! Choices (documented in the crate README section of the top-level README):
//! * **overlap** (`H ≤ 0`): the constant contact value `F(0)` (MercuryDPM, LIGGGHTS; ERRATA 3),
//!   so the force is continuous through contact; the paper applies nothing there;
//! * **rupture**: memoryless, as the paper's eq. 7: the bridge acts whenever `H < d_rup`. The
//!   force then depends on positions only, so it is conservative except for the jump at `d_rup`,
//!   which costs or gains at most `|F(d_rup)| · |v_n| Δt` per crossing;
//! * **bridge volume** `V_lb = fraction · (2r)³`, the 0.1 % "of the fluid particle volume"
//!   (ERRATA 6) of a fluid particle of the grain's size (the paper's particles share one radius).

use crate::bezier::BezierCurve;
use crate::{rabinovich, rupture};
use loam_base::term::Needs;
use loam_base::{Forces, ParamError, Real, State, StepContext, Term, TermError, TermId, TimeStepBound};
use rayon::prelude::*;

/// Parameters of `"capillary.bridge"` (scene files: `[[terms]] kind = "capillary.bridge"`).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BridgeParams {
    /// `γ_0`, the capillary coefficient of dry soil (`S = 0`), N/m (paper Table 2: 0.0 sand,
    /// 0.08 low cohesion, 0.15 clay in Example 1; 0.6–0.9 in the seepage examples).
    pub gamma_0: Real,
    /// `γ_mc` at the optimum saturation, N/m (default: `γ_0`).
    #[serde(default)]
    pub gamma_mc: Option<Real>,
    /// `γ_sat` at full saturation, N/m (default: `γ_0`).
    #[serde(default)]
    pub gamma_sat: Option<Real>,
    /// Optimum saturation `S_mc` in (0, 1) (paper Fig. 7b: 0.1).
    #[serde(default = "default_optimum")]
    pub optimum_saturation: Real,
    /// Contact angle `θ`, rad (default 30°, the value the authors' code hard-codes).
    #[serde(default = "default_angle")]
    pub contact_angle: Real,
    /// Bridge volume as a fraction of `(2r)³` (paper §3.2.1: 0.1 %).
    #[serde(default = "default_volume")]
    pub bridge_volume_fraction: Real,
    /// Bridges also form between grains and boundary particles.
    #[serde(default = "default_true")]
    pub with_boundaries: bool,
}

fn default_optimum() -> Real {
    0.1
}
fn default_angle() -> Real {
    30f64.to_radians()
}
fn default_volume() -> Real {
    1e-3
}
fn default_true() -> bool {
    true
}

impl BridgeParams {
    /// Dry soil with capillary coefficient `gamma_0` (N/m) and the other defaults.
    pub fn dry(gamma_0: Real) -> Self {
        BridgeParams {
            gamma_0,
            gamma_mc: None,
            gamma_sat: None,
            optimum_saturation: default_optimum(),
            contact_angle: default_angle(),
            bridge_volume_fraction: default_volume(),
            with_boundaries: true,
        }
    }

    /// Checks the parameters.
    pub fn validate(&self) -> Result<CapillaryBridge, ParamError> {
        let g0 = ParamError::non_negative("gamma_0", self.gamma_0)?;
        let gmc = ParamError::non_negative("gamma_mc", self.gamma_mc.unwrap_or(g0))?;
        let gsat = ParamError::non_negative("gamma_sat", self.gamma_sat.unwrap_or(g0))?;
        let smc = ParamError::in_range("optimum_saturation", self.optimum_saturation, 1e-3, 0.999, "in (0, 1)")?;
        let theta = ParamError::in_range(
            "contact_angle",
            self.contact_angle,
            0.0,
            1.5,
            "in [0, 1.5] rad (wetting)",
        )?;
        let frac = ParamError::in_range(
            "bridge_volume_fraction",
            self.bridge_volume_fraction,
            1e-9,
            0.1,
            "in (0, 0.1]",
        )?;
        Ok(CapillaryBridge {
            curve: BezierCurve {
                initial: g0,
                optimum_saturation: smc,
                optimum: gmc,
                saturated: gsat,
            },
            contact_angle: theta,
            volume_fraction: frac,
            with_boundaries: self.with_boundaries,
            saturation_dependent: false,
        })
    }
}

/// The validated term.
#[derive(Debug, Clone, PartialEq)]
pub struct CapillaryBridge {
    curve: BezierCurve,
    contact_angle: Real,
    volume_fraction: Real,
    with_boundaries: bool,
    saturation_dependent: bool,
}

/// Geometry of one bridge: Derjaguin radius (m), volume (m³), rupture gap (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bridge {
    /// `R = 2 r1 r2 / (r1 + r2)`, m.
    pub radius: Real,
    /// `V_lb`, m³.
    pub volume: Real,
    /// `d_rup`, m.
    pub rupture_gap: Real,
    /// Its constants for eq. 1.
    pub shape: rabinovich::BridgeShape,
}

impl CapillaryBridge {
    /// Stable id in scene files.
    pub const ID: TermId = "capillary.bridge";

    /// The bridge between grains of radii `r1`, `r2` (m).
    pub fn bridge(&self, r1: Real, r2: Real) -> Bridge {
        let radius = rabinovich::derjaguin_radius(r1, r2);
        let volume = self.volume_fraction * (2.0 * radius).powi(3);
        Bridge {
            radius,
            volume,
            rupture_gap: rupture::rupture_distance(radius, volume, self.contact_angle),
            shape: rabinovich::BridgeShape::new(radius, volume, self.contact_angle),
        }
    }

    /// Reads each grain's saturation from the water–soil coupling fields when `water` is true
    /// (the scene has water) and `Γ` is not the same at every saturation; otherwise every grain
    /// has `S = 0` and `Γ = γ_0`, and no coupling field is computed for this term.
    pub fn with_saturation(mut self, water: bool) -> Self {
        let c = &self.curve;
        self.saturation_dependent = water && !(c.initial == c.optimum && c.optimum == c.saturated);
        self
    }

    /// The curve `Γ(S)` (N/m).
    pub fn curve(&self) -> BezierCurve {
        self.curve
    }

    /// Contact angle `θ`, rad.
    pub fn contact_angle(&self) -> Real {
        self.contact_angle
    }

    /// Bridge volume as a fraction of `(2R)³`.
    pub fn volume_fraction(&self) -> Real {
        self.volume_fraction
    }

    /// True when bridges also form with boundary particles.
    pub fn with_boundaries(&self) -> bool {
        self.with_boundaries
    }

    /// True when `Γ` is read at each grain's saturation (see [`Self::with_saturation`]).
    pub fn is_saturation_dependent(&self) -> bool {
        self.saturation_dependent
    }

    /// True when every `γ` is 0: the term does nothing (sand).
    pub fn is_inert(&self) -> bool {
        self.max_coefficient() == 0.0
    }

    /// `Γ(S)`, N/m.
    pub fn coefficient(&self, saturation: Real) -> Real {
        self.curve.value(saturation)
    }

    /// The largest `Γ` over all saturations (the curve stays within its control values), N/m;
    /// 0 means the term does nothing.
    fn max_coefficient(&self) -> Real {
        self.curve.initial.max(self.curve.optimum).max(self.curve.saturated)
    }

    /// Signed force magnitude along `n̂ = x̂_k1k2` on `k1` (N, ≤ 0: attractive) at centre
    /// distance `dist` (m), for radii `r1`, `r2` and pair saturation `S`.
    /// Symmetric in `r1 ↔ r2` to the bit (the radii are ordered first), so the forces of a
    /// pair are exactly equal and opposite.
    pub fn pair_force(&self, dist: Real, r1: Real, r2: Real, saturation: Real) -> Real {
        let (r1, r2) = if r1 <= r2 { (r1, r2) } else { (r2, r1) };
        self.force_on_bridge(dist, r1, r2, &self.bridge(r1, r2), self.coefficient(saturation))
    }

    /// [`Self::pair_force`] with the pair's bridge already computed (`r1 ≤ r2`) and its
    /// `Γ(S)` (N/m).
    #[inline]
    fn force_on_bridge(&self, dist: Real, r1: Real, r2: Real, b: &Bridge, gamma: Real) -> Real {
        let gap = dist - r1 - r2;
        if gap >= b.rupture_gap || gamma == 0.0 {
            return 0.0;
        }
        b.shape.force(gap, gamma)
    }

    /// The bridge of a pair, reusing `cached` (the bridge of two grains of radius `cached_r`)
    /// when both radii equal it, the common case.
    fn bridge_of(&self, r1: Real, r2: Real, cached_r: Real, cached: &Bridge) -> Bridge {
        if r1 == cached_r && r2 == cached_r {
            *cached
        } else {
            self.bridge(r1, r2)
        }
    }

    /// Largest centre distance with a bridge for grains up to radius `r_max` (m).
    pub fn range(&self, r_max: Real) -> Real {
        2.0 * r_max + self.bridge(r_max, r_max).rupture_gap
    }
}

impl Term for CapillaryBridge {
    fn id(&self) -> TermId {
        Self::ID
    }

    fn needs(&self) -> Needs {
        Needs {
            soil_neighbors: true,
            boundary_neighbors: self.with_boundaries,
            coupling: self.saturation_dependent,
            ..Needs::NONE
        }
    }

    fn soil_range(&self, state: &State) -> Real {
        self.range(state.soil.radius.iter().copied().fold(0.0, Real::max))
    }

    fn accumulate(&self, ctx: &StepContext<'_>, forces: &mut Forces) -> Result<(), TermError> {
        let soil = &ctx.state.soil;
        if soil.is_empty() || self.max_coefficient() == 0.0 {
            return Ok(());
        }
        let grid = ctx.soil_grid()?;
        let walls = if self.with_boundaries && !ctx.state.boundary.is_empty() {
            Some(ctx.boundary_grid()?)
        } else {
            None
        };
        let r_max = soil.radius.iter().copied().fold(0.0, Real::max);
        // Each grain's saturation from the coupling fields (paper eq. 7: Γ(S)); a pair uses the
        // mean of its two grains, a grain–wall pair the grain's own. Without water, S = 0.
        let saturation: Option<&[Real]> = if self.saturation_dependent {
            Some(&ctx.coupling()?.soil_saturation)
        } else {
            None
        };
        let s_of = |i: usize| saturation.map_or(0.0, |s| s[i]);
        // `Γ` of a pair: the curve at the pair's saturation, or the one value of a term that
        // reads none (evaluated once here, not per pair).
        let dry_gamma = self.coefficient(0.0);
        let gamma_at = |s: Real| {
            if saturation.is_some() {
                self.coefficient(s)
            } else {
                dry_gamma
            }
        };
        // pair_force is 0 beyond each pair's own rupture gap; this is the largest reach.
        let reach = self.range(r_max);
        let cached = self.bridge(r_max, r_max);
        forces.soil.par_iter_mut().enumerate().for_each(|(i, f)| {
            let (xi, ri) = (soil.position[i], soil.radius[i]);
            let mut acc = loam_base::Vec3::zeros();
            grid.for_each_neighbor(&xi, reach, |j, d, r2| {
                let j = j as usize;
                let dist = r2.sqrt();
                if j == i || dist <= 0.0 {
                    return;
                }
                let rj = soil.radius[j];
                let (a, b) = if ri <= rj { (ri, rj) } else { (rj, ri) };
                let bridge = self.bridge_of(a, b, r_max, &cached);
                let gamma = gamma_at(0.5 * (s_of(i) + s_of(j)));
                acc += d * (self.force_on_bridge(dist, a, b, &bridge, gamma) / dist);
            });
            if let Some(walls) = walls {
                let bridge = self.bridge_of(ri, ri, r_max, &cached);
                walls.for_each_neighbor(&xi, self.range(ri), |_, d, r2| {
                    let dist = r2.sqrt();
                    if dist > 0.0 {
                        acc += d * (self.force_on_bridge(dist, ri, ri, &bridge, gamma_at(s_of(i))) / dist);
                    }
                });
            }
            *f += acc;
        });
        Ok(())
    }

    /// `capillary.stiffness`: the steepest slope of the bridge force is at contact,
    /// `k = |F(0)| / (R φ0²)` (from `f_sf = F(0)/(1 + H/(Rφ²))`); resolve `π √(m/k)` with 20 steps.
    fn bounds_are_static(&self) -> bool {
        true
    }

    fn soil_only(&self) -> bool {
        true
    }

    fn time_step_bounds(&self, ctx: &StepContext<'_>, _forces: &Forces, out: &mut Vec<TimeStepBound>) {
        let soil = &ctx.state.soil;
        let gamma = self.max_coefficient();
        if soil.is_empty() || gamma == 0.0 {
            return;
        }
        // The stiffest bridge is the largest; the lightest grain feels it most.
        let (r_max, m_min) = soil
            .radius
            .iter()
            .zip(&soil.mass)
            .fold((0.0, Real::INFINITY), |(r, m), (ri, mi)| {
                (Real::max(r, *ri), Real::min(m, *mi))
            });
        let b = self.bridge(r_max, r_max);
        let f0 = rabinovich::bridge_force(0.0, b.radius, b.volume, gamma, self.contact_angle).abs();
        let k = f0 / rabinovich::filling_depth(0.0, b.radius, b.volume);
        if k > 0.0 {
            // m* = m/2 for a pair of equal grains.
            out.push(TimeStepBound {
                name: "capillary.stiffness",
                max_dt: std::f64::consts::PI * (0.5 * m_min / k).sqrt() / 20.0,
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn clay() -> CapillaryBridge {
        BridgeParams::dry(0.15).validate().unwrap()
    }

    #[test]
    fn invalid_parameters_are_errors() {
        let mut p = BridgeParams::dry(-0.1);
        assert!(p.validate().unwrap_err().to_string().contains("gamma_0"));
        p = BridgeParams::dry(0.1);
        p.contact_angle = 2.0;
        assert!(p.validate().unwrap_err().to_string().contains("contact_angle"));
        p = BridgeParams::dry(0.1);
        p.bridge_volume_fraction = 0.0;
        assert!(p.validate().unwrap_err().to_string().contains("bridge_volume_fraction"));
    }

    #[test]
    fn zero_beyond_rupture_and_contact_value_in_overlap() {
        let t = clay();
        let r = 0.005;
        let b = t.bridge(r, r);
        assert_eq!(t.pair_force(2.0 * r + b.rupture_gap * 1.0001, r, r, 0.0), 0.0);
        assert!(t.pair_force(2.0 * r + b.rupture_gap * 0.9999, r, r, 0.0) < 0.0);
        let f0 = t.pair_force(2.0 * r, r, r, 0.0);
        assert_eq!(t.pair_force(1.5 * r, r, r, 0.0), f0);
        // F(0) = Γ 2πR (cos θ + sin φ0 sin(φ0 + θ)) with φ0 = (2V/(πR³))^¼ (ERRATA 3)
        let phi0 = (2.0 * b.volume / (std::f64::consts::PI * r.powi(3))).powf(0.25);
        let th = 30f64.to_radians();
        let expect = -0.15 * 2.0 * std::f64::consts::PI * r * (th.cos() + phi0.sin() * (phi0 + th).sin());
        assert!((f0 / expect - 1.0).abs() < 1e-12);
        // Sand: nothing at all.
        assert_eq!(
            BridgeParams::dry(0.0)
                .validate()
                .unwrap()
                .pair_force(2.0 * r, r, r, 0.0),
            0.0
        );
    }

    proptest! {
        /// Attractive, never pushing grains apart, continuous-in-value below rupture, and
        /// zero at and beyond the rupture gap.
        #[test]
        fn attractive_within_rupture(r1 in 1e-4..1e-2f64, ratio in 0.5..2.0f64, s in 0.0..1.5f64, g in 0.0..1.0f64) {
            let t = BridgeParams::dry(g).validate().unwrap();
            let r2 = r1 * ratio;
            let b = t.bridge(r1, r2);
            let dist = (r1 + r2) * s.max(0.5) + 0.0;
            let f = t.pair_force(dist, r1, r2, 0.0);
            prop_assert!(f <= 0.0);
            if dist - r1 - r2 >= b.rupture_gap { prop_assert_eq!(f, 0.0); }
            prop_assert_eq!(t.pair_force(dist, r1, r2, 0.0), t.pair_force(dist, r2, r1, 0.0));
        }
    }
}
