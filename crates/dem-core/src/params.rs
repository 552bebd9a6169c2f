//! The soil material and the contact term's parameters.

use loam_base::{ParamError, Real};

/// Normal contact law.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ContactLaw {
    /// The paper's linear spring ([Hentz 2004]), `K_N = E · 2 r1 r2/(r1 + r2)`.
    #[default]
    Linear,
    /// Hertz, `F = 4/3 E* √R* δ^{3/2}`.
    Hertz,
}

/// The soil material (scene files: `[soil]`); the grain radius comes from the scene.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SoilMaterial {
    /// Grain density, kg/m³ (paper: 2700).
    #[serde(default = "default_density")]
    pub density: Real,
    /// Young's modulus `E`, Pa (paper: 1e5).
    #[serde(default = "default_modulus")]
    pub youngs_modulus: Real,
    /// Poisson's ratio `ν` (paper: 0.3).
    #[serde(default = "default_poisson")]
    pub poisson_ratio: Real,
    /// Normal coefficient of restitution in (0, 1].
    #[serde(default = "default_restitution")]
    pub restitution: Real,
    /// Friction angle `φ`, rad (paper: 0.5): `|F_t| ≤ |F_n| tan φ`.
    #[serde(default = "default_friction")]
    pub friction_angle: Real,
    /// Normal contact law.
    #[serde(default)]
    pub contact_law: ContactLaw,
    /// Grains rotate (solid spheres, torque from the tangential force). The paper's model has
    /// no rotation (`false`): grains then slide like blocks and hold arches far wider than real
    /// sand does.
    #[serde(default = "default_rotation")]
    pub rotation: bool,
    /// Rolling friction coefficient `μ_r` (dimensionless; 0: none). Spheres without it roll
    /// apart and form no heap; 0.05–0.3 gives sand-like heaps ([Ai 2011]).
    #[serde(default)]
    pub rolling_friction: Real,
}

fn default_rotation() -> bool {
    true
}

fn default_density() -> Real {
    2700.0
}
fn default_modulus() -> Real {
    1e5
}
fn default_poisson() -> Real {
    0.3
}
fn default_restitution() -> Real {
    0.5
}
fn default_friction() -> Real {
    0.5
}

impl Default for SoilMaterial {
    fn default() -> Self {
        SoilMaterial {
            density: default_density(),
            youngs_modulus: default_modulus(),
            poisson_ratio: default_poisson(),
            restitution: default_restitution(),
            friction_angle: default_friction(),
            contact_law: ContactLaw::Linear,
            rotation: true,
            rolling_friction: 0.0,
        }
    }
}

/// Validated soil material.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Soil {
    /// Density, kg/m³.
    pub density: Real,
    /// Young's modulus, Pa.
    pub youngs_modulus: Real,
    /// Poisson's ratio.
    pub poisson_ratio: Real,
    /// Restitution.
    pub restitution: Real,
    /// `tan φ`.
    pub tan_friction: Real,
    /// Law.
    pub contact_law: ContactLaw,
    /// Grains rotate.
    pub rotation: bool,
    /// Rolling friction `μ_r`.
    pub rolling_friction: Real,
    /// `E* = E / (2(1 − ν²))` for two grains of this material, Pa.
    pub pair_modulus: Real,
    /// Tangential to normal stiffness ratio `2(1 − ν)/(2 − ν)` (Mindlin).
    pub tangential_ratio: Real,
    /// Normal damping ratio `ζ` that yields `restitution` with a non-pulling dashpot
    /// ([`crate::contact::damping_ratio_without_tension`] for this law).
    pub damping_ratio: Real,
}

impl SoilMaterial {
    /// Checks the parameters.
    pub fn validate(&self) -> Result<Soil, ParamError> {
        let e = ParamError::positive("youngs_modulus", self.youngs_modulus)?;
        let nu = ParamError::in_range("poisson_ratio", self.poisson_ratio, 0.0, 0.499, "in [0, 0.5)")?;
        let phi = ParamError::in_range("friction_angle", self.friction_angle, 0.0, 1.5, "in [0, 1.5] rad")?;
        let restitution = ParamError::in_range("restitution", self.restitution, 1e-3, 1.0, "in (0, 1]")?;
        Ok(Soil {
            density: ParamError::positive("density", self.density)?,
            youngs_modulus: e,
            poisson_ratio: nu,
            restitution,
            tan_friction: phi.tan(),
            contact_law: self.contact_law,
            rotation: self.rotation,
            rolling_friction: ParamError::in_range("rolling_friction", self.rolling_friction, 0.0, 1.0, "in [0, 1]")?,
            pair_modulus: crate::contact::effective_modulus(e, nu, e, nu),
            tangential_ratio: 2.0 * (1.0 - nu) / (2.0 - nu),
            damping_ratio: crate::contact::damping_ratio_without_tension(
                match self.contact_law {
                    ContactLaw::Linear => crate::contact::Law::Linear,
                    ContactLaw::Hertz => crate::contact::Law::Hertz,
                },
                restitution,
            ),
        })
    }
}

impl Soil {
    /// Mass of a grain of radius `r` (m), kg.
    pub fn grain_mass(&self, radius: Real) -> Real {
        self.density * 4.0 / 3.0 * std::f64::consts::PI * radius.powi(3)
    }
}

/// Parameters of the contact term `"dem.contact"`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ContactParams {
    /// Fraction of the Rayleigh step used as the time-step bound (paper eq. 18).
    #[serde(default = "default_fraction")]
    pub rayleigh_fraction: Real,
}

fn default_fraction() -> Real {
    0.2
}

impl Default for ContactParams {
    fn default() -> Self {
        ContactParams {
            rayleigh_fraction: default_fraction(),
        }
    }
}
