//! Solver configuration: the water material, the active terms by stable id, and settings.

use loam_base::{ParamError, Real, Term, Vec3};
use sph_core::{AkinciBoundaryParams, DfsphParams, Water, WaterParams, WcsphParams};

/// How a term runs on the GPU backend (`loam run --backend gpu`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GpuSupport {
    /// Its WGSL twin runs on the device; the `gpu` crate registers its kernels
    /// (`gpu::GPU_TERMS`, checked against this registry by a test).
    Kernels,
    /// CPU only: the GPU backend refuses a scene with this term, naming it.
    CpuOnly,
}

/// A term's registry entry: its stable id and the backends that run it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TermEntry {
    /// The stable id (`kind = "…"` in scene files).
    pub id: &'static str,
    /// Whether the GPU backend runs it.
    pub gpu: GpuSupport,
}

/// The registry entries, one per [`TermConfig`] variant.
mod entries {
    use super::{GpuSupport::Kernels, TermEntry};
    pub const WCSPH: TermEntry = TermEntry {
        id: sph_core::Wcsph::ID,
        gpu: Kernels,
    };
    pub const DFSPH: TermEntry = TermEntry {
        id: sph_core::Dfsph::ID,
        gpu: Kernels,
    };
    pub const AKINCI_BOUNDARY: TermEntry = TermEntry {
        id: sph_core::AkinciBoundary::ID,
        gpu: Kernels,
    };
    pub const DEM_CONTACT: TermEntry = TermEntry {
        id: dem_core::DemContact::ID,
        gpu: Kernels,
    };
    pub const CAPILLARY_BRIDGE: TermEntry = TermEntry {
        id: capillary::CapillaryBridge::ID,
        gpu: Kernels,
    };
    pub const SEEPAGE_DRAG: TermEntry = TermEntry {
        id: seepage::Drag::ID,
        gpu: Kernels,
    };
    pub const SEEPAGE_BUOYANCY: TermEntry = TermEntry {
        id: seepage::Buoyancy::ID,
        gpu: Kernels,
    };
    pub const ADHESION: TermEntry = TermEntry {
        id: adhesion::Adhesion::ID,
        gpu: Kernels,
    };
}

/// A physics term and its parameters, by stable id (`kind = "sph.wcsph"` in scene files).
///
/// The term registry: a term is one variant here (with its `#[serde(rename)]` id), one entry in
/// [`TermConfig::REGISTRY`] (its id and GPU support) and one arm in each of
/// [`TermConfig::entry`] and [`TermConfig::build`]; the compiler points at the two `match`es, and
/// the `registry_lists_every_variant` test fails when a variant is missing from the registry
/// (see `docs/ARCHITECTURE.md`, "Adding a term").
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "kind")]
pub enum TermConfig {
    /// `"sph.wcsph"`: pressure and artificial viscosity between water particles.
    #[serde(rename = "sph.wcsph")]
    Wcsph(WcsphParams),
    /// `"sph.dfsph"`: incompressible water (the divergence-free and constant-density solves)
    /// and laminar viscosity; the alternative to `"sph.wcsph"`.
    #[serde(rename = "sph.dfsph")]
    Dfsph(DfsphParams),
    /// `"sph.akinci_boundary"`: pressure and friction of boundary particles on water.
    #[serde(rename = "sph.akinci_boundary")]
    AkinciBoundary(AkinciBoundaryParams),
    /// `"dem.contact"`: normal and tangential contact between grains and with boundaries.
    #[serde(rename = "dem.contact")]
    DemContact(dem_core::ContactParams),
    /// `"capillary.bridge"`: the attractive liquid-bridge force between grains (paper eq. 7).
    #[serde(rename = "capillary.bridge")]
    CapillaryBridge(capillary::BridgeParams),
    /// `"seepage.drag"`: the seepage drag between grains and water (paper eq. 12–13).
    #[serde(rename = "seepage.drag")]
    SeepageDrag(seepage::DragParams),
    /// `"seepage.buoyancy"`: the water pressure on grains and its reaction (paper eq. 14–15).
    #[serde(rename = "seepage.buoyancy")]
    SeepageBuoyancy(seepage::BuoyancyParams),
    /// `"adhesion.akinci"`: water drawn towards grains (paper eq. 16–17).
    #[serde(rename = "adhesion.akinci")]
    Adhesion(adhesion::AdhesionParams),
}

/// What [`TermConfig::build`] made of a term.
pub enum BuiltTerm {
    /// The term runs.
    Active(Box<dyn Term>),
    /// The term would do nothing in this scene and is left out; the reason says why
    /// (listed in `run.json` under `pruned_terms`).
    Pruned(String),
}

impl TermConfig {
    /// Every term this build knows, in documentation order.
    pub const REGISTRY: &'static [TermEntry] = &[
        entries::WCSPH,
        entries::DFSPH,
        entries::AKINCI_BOUNDARY,
        entries::DEM_CONTACT,
        entries::CAPILLARY_BRIDGE,
        entries::SEEPAGE_DRAG,
        entries::SEEPAGE_BUOYANCY,
        entries::ADHESION,
    ];

    /// The registry entry of this term.
    pub fn entry(&self) -> TermEntry {
        match self {
            TermConfig::Wcsph(_) => entries::WCSPH,
            TermConfig::Dfsph(_) => entries::DFSPH,
            TermConfig::AkinciBoundary(_) => entries::AKINCI_BOUNDARY,
            TermConfig::DemContact(_) => entries::DEM_CONTACT,
            TermConfig::CapillaryBridge(_) => entries::CAPILLARY_BRIDGE,
            TermConfig::SeepageDrag(_) => entries::SEEPAGE_DRAG,
            TermConfig::SeepageBuoyancy(_) => entries::SEEPAGE_BUOYANCY,
            TermConfig::Adhesion(_) => entries::ADHESION,
        }
    }

    /// The registry entry of a term id (`None`: a custom term added through
    /// [`crate::SolverBuilder::term`]).
    pub fn entry_of(id: &str) -> Option<TermEntry> {
        Self::REGISTRY.iter().copied().find(|e| e.id == id)
    }

    /// The stable id of this term.
    pub fn id(&self) -> &'static str {
        self.entry().id
    }

    /// Whether this term is a pressure projection (incompressible water, `sph.dfsph`): the
    /// other water terms then leave the pressure to it.
    pub fn is_projection(&self) -> bool {
        matches!(self, TermConfig::Dfsph(_))
    }

    /// Validates the parameters and builds the CPU term, or prunes it when it would do
    /// nothing in this scene: a coupling term (seepage, adhesion) without both water and soil,
    /// a capillary bridge or adhesion whose coefficients are all zero. `incompressible`: the
    /// scene's water is `sph.dfsph` (the walls then add only their friction).
    pub fn build(
        &self,
        water: Option<&Water>,
        soil: Option<&dem_core::Soil>,
        incompressible: bool,
    ) -> Result<BuiltTerm, ParamError> {
        let need_water = || {
            water.ok_or_else(|| {
                ParamError::Inconsistent(format!(
                    "term `{}` acts on water, but the scene defines no water material",
                    self.id()
                ))
            })
        };
        let need_soil = || {
            soil.ok_or_else(|| {
                ParamError::Inconsistent(format!(
                    "term `{}` acts on soil, but the scene defines no soil material",
                    self.id()
                ))
            })
        };
        let coupling = || match (water, soil) {
            (Some(w), Some(_)) => Ok(w),
            (None, _) => Err("the scene has no water".to_owned()),
            (_, None) => Err("the scene has no soil".to_owned()),
        };
        let active = |t: Box<dyn Term>| Ok(BuiltTerm::Active(t));
        match self {
            TermConfig::Wcsph(p) => active(Box::new(p.validate(need_water()?)?)),
            TermConfig::Dfsph(p) => active(Box::new(p.validate(need_water()?)?)),
            TermConfig::AkinciBoundary(p) => {
                let walls = p.validate(need_water()?)?;
                active(Box::new(if incompressible { walls.friction_only() } else { walls }))
            }
            TermConfig::DemContact(p) => active(Box::new(p.validate(need_soil()?)?)),
            TermConfig::CapillaryBridge(p) => {
                need_soil()?;
                let term = p.validate()?;
                if term.is_inert() {
                    return Ok(BuiltTerm::Pruned("every capillary coefficient γ is 0".into()));
                }
                active(Box::new(term.with_saturation(water.is_some())))
            }
            TermConfig::SeepageDrag(p) => match coupling() {
                Ok(w) => active(Box::new(p.validate(w)?)),
                Err(why) => {
                    // Still check the parameters, so a typo is reported in every scene.
                    ParamError::positive("drag_coefficient", p.drag_coefficient)?;
                    Ok(BuiltTerm::Pruned(why))
                }
            },
            TermConfig::SeepageBuoyancy(p) => match coupling() {
                Ok(w) => active(Box::new(p.validate(w)?)),
                Err(why) => Ok(BuiltTerm::Pruned(why)),
            },
            TermConfig::Adhesion(p) => {
                if p.is_inert() {
                    return Ok(BuiltTerm::Pruned("every adhesion coefficient β is 0".into()));
                }
                match coupling() {
                    Ok(w) => active(Box::new(p.validate(w)?)),
                    Err(why) => Ok(BuiltTerm::Pruned(why)),
                }
            }
        }
    }
}

/// What to do when a fixed time step exceeds the smallest stability bound.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BoundViolation {
    /// Stop with [`crate::SolverError::StepAboveBound`] before the step is taken (default).
    #[default]
    Error,
    /// Take the step and count the violation in the run statistics.
    Record,
}

/// Solver settings.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SolverSettings {
    /// Gravitational acceleration, m/s².
    pub gravity: [Real; 3],
    /// Largest step the adaptive choice may take, s.
    pub max_dt: Real,
    /// A step below this is an error (the simulation has become too stiff), s.
    pub min_dt: Real,
    /// Force this step instead of the adaptive one, s.
    pub fixed_dt: Option<Real>,
    /// What to do when `fixed_dt` exceeds a stability bound.
    pub bound_violation: BoundViolation,
    /// Steps between reorderings of the particles along a Morton curve (0: never).
    pub reorder_interval: u32,
    /// The most sub-steps the grains may take in one water step (1: none). When the soil's
    /// bounds (`dem.rayleigh`, `dem.contact_time`, `capillary.stiffness`) are below the
    /// water's step, the grains take `k = ⌈Δt_water / Δt_soil⌉` sub-steps, at most this many
    /// (the water's step is shortened to `max_soil_substeps` soil steps beyond that). Either
    /// backend, adaptive steps (not with `fixed_dt`), scenes with water and grains.
    pub max_soil_substeps: u32,
    /// What happens to particles that leave the scene's domain: `"stop"` the run naming them
    /// (default), or `"remove"` them and count them in `run.json`.
    pub escaped: crate::watchdog::Escaped,
}

impl Default for SolverSettings {
    fn default() -> Self {
        SolverSettings {
            gravity: [0.0, 0.0, -9.81],
            max_dt: 5e-3,
            min_dt: 1e-9,
            fixed_dt: None,
            bound_violation: BoundViolation::Error,
            reorder_interval: 25,
            max_soil_substeps: 32,
            escaped: Default::default(),
        }
    }
}

impl SolverSettings {
    /// Gravity as a vector.
    pub fn gravity(&self) -> Vec3 {
        Vec3::from(self.gravity)
    }

    /// Checks the settings.
    pub fn validate(&self) -> Result<(), ParamError> {
        if !self.gravity.iter().all(|g| g.is_finite()) {
            return Err(ParamError::Inconsistent(format!(
                "`gravity` must be finite, got {:?}",
                self.gravity
            )));
        }
        ParamError::positive("max_dt", self.max_dt)?;
        ParamError::positive("min_dt", self.min_dt)?;
        if self.min_dt > self.max_dt {
            return Err(ParamError::Inconsistent(format!(
                "`min_dt` ({}) must not exceed `max_dt` ({})",
                self.min_dt, self.max_dt
            )));
        }
        if let Some(dt) = self.fixed_dt {
            ParamError::positive("fixed_dt", dt)?;
        }
        if self.max_soil_substeps == 0 {
            return Err(ParamError::Inconsistent(
                "`max_soil_substeps` must be at least 1 (1: the grains step with the water)".into(),
            ));
        }
        Ok(())
    }
}

/// Everything the solver needs besides the initial state.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SolverConfig {
    /// The water material, if the scene has water.
    #[serde(default)]
    pub water: Option<WaterParams>,
    /// The soil material, if the scene has soil.
    #[serde(default)]
    pub soil: Option<dem_core::SoilMaterial>,
    /// Active terms, applied in this order.
    #[serde(default)]
    pub terms: Vec<TermConfig>,
    /// How the water–soil coupling fields are computed (porosity clamp, wetness memory).
    #[serde(default)]
    pub coupling: seepage::CouplingParams,
    /// The named soil bodies (for per-body term parameters); empty for hand-made states.
    #[serde(default)]
    pub soil_bodies: Vec<loam_base::SoilBody>,
    /// Solver settings.
    #[serde(default)]
    pub settings: SolverSettings,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_term_ids_list_the_valid_ones() {
        let e = serde_json::from_str::<TermConfig>(r#"{"kind":"sph.wcsp"}"#)
            .unwrap_err()
            .to_string();
        assert!(e.contains("sph.wcsph") && e.contains("sph.akinci_boundary"), "{e}");
    }

    #[test]
    fn misspelt_term_parameters_are_rejected() {
        let e = serde_json::from_str::<TermConfig>(r#"{"kind":"sph.wcsph","viscosty":0.1}"#)
            .unwrap_err()
            .to_string();
        assert!(e.contains("viscosty"), "{e}");
        let e = serde_json::from_str::<TermConfig>(r#"{"kind":"sph.akinci_boundary","fricton":0.1}"#)
            .unwrap_err()
            .to_string();
        assert!(e.contains("fricton"), "{e}");
    }

    /// serde's error for an unknown id lists every variant's id: each must be in the registry
    /// (and each registry id must name a variant, so no registry entry is left dangling).
    #[test]
    fn registry_lists_every_variant() {
        let e = serde_json::from_str::<TermConfig>(r#"{"kind":"no.such_term"}"#)
            .unwrap_err()
            .to_string();
        let listed: Vec<&str> = e
            .split("expected one of ")
            .nth(1)
            .expect("serde lists the variants")
            .split(", ")
            .map(|v| v.trim_matches(|c: char| c == '`' || c.is_whitespace()))
            .map(|v| v.split('`').next().unwrap_or(v))
            .collect();
        let registered: Vec<&str> = TermConfig::REGISTRY.iter().map(|e| e.id).collect();
        assert_eq!(
            listed, registered,
            "a TermConfig variant is missing from TermConfig::REGISTRY: {e}"
        );
    }

    #[test]
    fn ids_round_trip() {
        let all = [
            TermConfig::Wcsph(WcsphParams::default()),
            TermConfig::Dfsph(DfsphParams::default()),
            TermConfig::AkinciBoundary(AkinciBoundaryParams { friction: 0.0 }),
            TermConfig::DemContact(dem_core::ContactParams::default()),
            TermConfig::CapillaryBridge(capillary::BridgeParams::dry(0.1)),
            TermConfig::SeepageDrag(seepage::DragParams {
                drag_coefficient: 0.05,
                by_body: Default::default(),
            }),
            TermConfig::SeepageBuoyancy(seepage::BuoyancyParams::default()),
            TermConfig::Adhesion(adhesion::AdhesionParams {
                beta_0: 1.0,
                beta_mc: 1.2,
                beta_sat: 0.3,
                optimum_saturation: 0.1,
            }),
        ];
        let ids: Vec<&str> = TermConfig::REGISTRY.iter().map(|e| e.id).collect();
        assert_eq!(all.iter().map(|t| t.id()).collect::<Vec<_>>(), ids);
        for t in all {
            let s = serde_json::to_string(&t).unwrap();
            assert!(s.contains(t.id()));
            assert_eq!(serde_json::from_str::<TermConfig>(&s).unwrap(), t);
        }
    }

    #[test]
    fn inert_and_uncoupled_terms_are_pruned_with_a_reason() {
        let water = WaterParams::new(0.001, 20.0).validate().unwrap();
        let soil = dem_core::SoilMaterial::default().validate().unwrap();
        let pruned = |t: TermConfig, w: Option<&Water>, s: Option<&dem_core::Soil>| match t.build(w, s, false).unwrap()
        {
            BuiltTerm::Pruned(why) => Some(why),
            BuiltTerm::Active(_) => None,
        };
        let zero = adhesion::AdhesionParams {
            beta_0: 0.0,
            beta_mc: 0.0,
            beta_sat: 0.0,
            optimum_saturation: 0.1,
        };
        assert!(
            pruned(TermConfig::Adhesion(zero.clone()), Some(&water), Some(&soil))
                .unwrap()
                .contains("β")
        );
        let buoy = TermConfig::SeepageBuoyancy(seepage::BuoyancyParams::default());
        assert!(pruned(buoy.clone(), None, Some(&soil)).unwrap().contains("no water"));
        assert!(pruned(buoy.clone(), Some(&water), None).unwrap().contains("no soil"));
        assert!(pruned(buoy, Some(&water), Some(&soil)).is_none());
        let sand = TermConfig::CapillaryBridge(capillary::BridgeParams::dry(0.0));
        assert!(pruned(sand, None, Some(&soil)).unwrap().contains("γ"));
        // Bad parameters are errors even where the term would be pruned.
        assert!(
            TermConfig::SeepageDrag(seepage::DragParams {
                drag_coefficient: -1.0,
                by_body: Default::default()
            })
            .build(None, Some(&soil), false)
            .is_err()
        );
    }

    #[test]
    fn water_terms_without_water_are_an_error() {
        let e = match TermConfig::Wcsph(WcsphParams::default()).build(None, None, false) {
            Err(e) => e.to_string(),
            Ok(_) => panic!("built without water"),
        };
        assert!(e.contains("no water material"), "{e}");
    }
}
