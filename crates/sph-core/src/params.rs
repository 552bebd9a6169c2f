//! The water material: user parameters and their validated form.

use crate::{eos, kernel::CubicSpline};
use loam_base::{ParamError, Real};

/// The water material, independent of the resolution (scene files: `[water]`).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WaterMaterial {
    /// Rest density `ρ0`, kg/m³ (paper: 1000).
    #[serde(default = "default_rest_density")]
    pub rest_density: Real,
    /// Numerical speed of sound `c`, m/s. WCSPH keeps density errors near `(|v|/c)²`; choose
    /// at least 10× the largest expected flow speed (e.g. `10 √(2 g H)` for a dam break).
    pub speed_of_sound: Real,
    /// Tait exponent `γ` ([Becker 2007]: 7).
    #[serde(default = "default_exponent")]
    pub tait_exponent: i32,
    /// Factor in `[0, 1]` on negative pressure; 0 clamps tension (default).
    #[serde(default)]
    pub negative_pressure_scale: Real,
}

impl WaterMaterial {
    /// Water of the paper (ρ0 = 1000 kg/m³, γ = 7) with the given speed of sound.
    pub fn new(speed_of_sound: Real) -> Self {
        WaterMaterial {
            rest_density: default_rest_density(),
            speed_of_sound,
            tait_exponent: default_exponent(),
            negative_pressure_scale: 0.0,
        }
    }
}

/// The water material at a resolution: what the solver is configured with.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WaterParams {
    /// Particle radius `r`, m. Particles are spaced `2r`; the kernel support is `4r`.
    pub particle_radius: Real,
    /// The material.
    pub material: WaterMaterial,
}

fn default_rest_density() -> Real {
    1000.0
}
fn default_exponent() -> i32 {
    7
}

impl WaterParams {
    /// Water of the paper (ρ0 = 1000 kg/m³, γ = 7) with the given radius and speed of sound.
    pub fn new(particle_radius: Real, speed_of_sound: Real) -> Self {
        WaterParams {
            particle_radius,
            material: WaterMaterial::new(speed_of_sound),
        }
    }

    /// Checks the parameters and derives the constants.
    pub fn validate(&self) -> Result<Water, ParamError> {
        let particle_radius = ParamError::positive("particle_radius", self.particle_radius)?;
        let m = &self.material;
        let rest_density = ParamError::positive("rest_density", m.rest_density)?;
        let speed_of_sound = ParamError::positive("speed_of_sound", m.speed_of_sound)?;
        if !(1..=15).contains(&m.tait_exponent) {
            return Err(ParamError::OutOfRange {
                name: "tait_exponent",
                value: m.tait_exponent as f64,
                expected: "an integer in 1..=15 (usually 7)",
            });
        }
        let negative_pressure_scale = ParamError::in_range(
            "negative_pressure_scale",
            m.negative_pressure_scale,
            0.0,
            1.0,
            "in [0, 1]",
        )?;
        Ok(Water {
            particle_radius,
            rest_density,
            speed_of_sound,
            exponent: m.tait_exponent,
            negative_pressure_scale,
            stiffness: eos::tait_stiffness(rest_density, speed_of_sound, m.tait_exponent),
            kernel: CubicSpline::for_particle_radius(particle_radius),
        })
    }
}

/// Validated water material with its derived constants.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Water {
    /// Particle radius, m.
    pub particle_radius: Real,
    /// Rest density, kg/m³.
    pub rest_density: Real,
    /// Speed of sound, m/s.
    pub speed_of_sound: Real,
    /// Tait exponent.
    pub exponent: i32,
    /// Factor on negative pressure.
    pub negative_pressure_scale: Real,
    /// Tait stiffness `B = ρ0 c²/γ`, Pa.
    pub stiffness: Real,
    /// The SPH kernel (support radius `4r`).
    pub kernel: CubicSpline,
}

impl Water {
    /// Spacing of the particle lattice `2r`, m.
    pub fn spacing(&self) -> Real {
        2.0 * self.particle_radius
    }

    /// Mass of one particle `ρ0 (2r)³`, kg (one lattice cell of water).
    pub fn particle_mass(&self) -> Real {
        self.rest_density * self.spacing().powi(3)
    }

    /// Pressure from density with this material's equation of state, Pa.
    #[inline]
    pub fn pressure(&self, density: Real) -> Real {
        eos::tait_pressure(
            density,
            self.rest_density,
            self.stiffness,
            self.exponent,
            self.negative_pressure_scale,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn impossible_values_are_rejected_with_their_name() {
        let mut p = WaterParams::new(0.01, 20.0);
        assert!(p.validate().is_ok());
        p.particle_radius = -1.0;
        assert!(p.validate().unwrap_err().to_string().contains("particle_radius"));
        p.particle_radius = 0.01;
        p.material.speed_of_sound = f64::NAN;
        assert!(p.validate().unwrap_err().to_string().contains("speed_of_sound"));
        p.material.speed_of_sound = 20.0;
        p.material.tait_exponent = 0;
        assert!(p.validate().unwrap_err().to_string().contains("tait_exponent"));
    }

    #[test]
    fn misspelt_keys_are_rejected() {
        let r: Result<WaterParams, _> =
            serde_json::from_str(r#"{"particle_radius":0.01,"material":{"speed_of_sound":20,"rest_densty":1000}}"#);
        assert!(r.unwrap_err().to_string().contains("rest_densty"));
    }
}
