//! Every assembled WGSL module, in one place: the host modules compile them, and
//! `every_shader_parses_and_validates` (naga, no adapter needed) checks them in plain
//! `cargo test`. Each module is the `WORKGROUP_SIZE` header, the shared parts it needs
//! (`grid_common.wgsl`, the cubic spline, Γ(S)) and its own file under `shaders/`.

use crate::grid::{BEZIER, GRID_COMMON, SPH_KERNEL, shader};

/// The prefix sum (its own block size, 256; no shared parts).
pub(crate) const SCAN: &str = include_str!("shaders/scan.wgsl");

/// A module with the grid queries and the cubic spline.
fn with_grid(own: &str) -> String {
    shader(&[GRID_COMMON, SPH_KERNEL, own])
}

/// A coupling module: grid queries, the cubic spline and Γ(S).
fn with_grid_and_curve(own: &str) -> String {
    shader(&[GRID_COMMON, SPH_KERNEL, BEZIER, own])
}

macro_rules! modules {
    ($($name:ident => $assemble:ident),* $(,)?) => {
        $(
            #[doc = concat!("`shaders/", stringify!($name), ".wgsl`, assembled.")]
            pub(crate) fn $name() -> String {
                $assemble(include_str!(concat!("shaders/", stringify!($name), ".wgsl")))
            }
        )*

        /// Every assembled module, by name (the prefix sum included).
        #[cfg_attr(not(test), allow(dead_code))]
        pub(crate) fn all() -> Vec<(&'static str, String)> {
            let mut all = vec![("scan", SCAN.to_owned())];
            $(all.push((stringify!($name), $name()));)*
            all
        }
    };
}

modules! {
    grid_bin => with_grid,
    grid_scatter => with_grid,
    grid_sort => with_grid,
    grid_gather => with_grid,
    grid_count => with_grid,
    sph_density => with_grid,
    sph_forces => with_grid,
    step_reduce => with_grid,
    integrate => with_grid,
    water_reorder => with_grid,
    dem_contact => with_grid,
    soil_integrate => with_grid,
    capillary_bridge => with_curve,
    coupling_fields => with_grid_and_curve,
    seepage_drag => with_grid_and_curve,
    seepage_buoyancy => with_grid_and_curve,
    adhesion => with_grid_and_curve,
}

/// The bridge: grid queries and Γ(S), no SPH kernel.
fn with_curve(own: &str) -> String {
    shader(&[GRID_COMMON, BEZIER, own])
}

#[cfg(test)]
mod tests {
    /// Every module the kernels compile parses and validates with naga (wgpu's own shader
    /// compiler), on any machine: no adapter is needed. Also checks that every `@binding`
    /// is declared once per module and that the workgroup size is the Rust one.
    use std::mem::size_of;

    /// Each uniform struct of the Rust side with its WGSL twin (module, struct name): their
    /// sizes must agree (a field added on one side only fails here, without an adapter).
    const UNIFORMS: &[(&str, &str, usize)] = &[
        (
            "coupling_fields",
            "Coupling",
            size_of::<crate::coupling::FieldsUniform>(),
        ),
        ("seepage_drag", "Drag", size_of::<crate::coupling::DragUniform>()),
        (
            "seepage_buoyancy",
            "Buoyancy",
            size_of::<crate::coupling::BuoyancyUniform>(),
        ),
        ("adhesion", "Adhesion", size_of::<crate::coupling::AdhesionUniform>()),
        ("sph_density", "Fluid", size_of::<crate::density::FluidUniform>()),
        ("grid_bin", "Grid", size_of::<crate::grid::GridUniform>()),
        ("grid_count", "Query", size_of::<crate::grid::QueryUniform>()),
        ("scan", "Scan", size_of::<crate::grid::ScanUniform>()),
        ("dem_contact", "Contact", size_of::<crate::soil::ContactUniform>()),
        ("capillary_bridge", "Bridge", size_of::<crate::soil::BridgeUniform>()),
        (
            "soil_integrate",
            "Integrate",
            size_of::<crate::soil::IntegrateUniform>(),
        ),
        ("sph_forces", "Forces", size_of::<crate::water::ForcesUniform>()),
        ("step_reduce", "Reduce", size_of::<crate::water::ReduceUniform>()),
        ("integrate", "Integrate", size_of::<crate::water::IntegrateUniform>()),
        ("water_reorder", "Reorder", size_of::<[u32; 4]>()),
    ];

    #[test]
    fn every_shader_parses_and_validates() {
        let all = super::all();
        let files = std::fs::read_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/src/shaders"))
            .unwrap()
            .filter(|e| {
                let name = e.as_ref().unwrap().file_name().to_string_lossy().into_owned();
                !["grid_common.wgsl", "sph_kernel.wgsl", "bezier.wgsl"].contains(&name.as_str())
            })
            .count();
        assert_eq!(all.len(), files, "every kernel file under shaders/ is assembled here");
        for (name, source) in all {
            let module = naga::front::wgsl::parse_str(&source)
                .unwrap_or_else(|e| panic!("{name}: {}", e.emit_to_string(&source)));
            naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::empty())
                .validate(&module)
                .unwrap_or_else(|e| panic!("{name}: {}", e.emit_to_string(&source)));
            let mut bindings: Vec<(u32, u32)> = module
                .global_variables
                .iter()
                .filter_map(|(_, v)| v.binding.as_ref().map(|b| (b.group, b.binding)))
                .collect();
            let declared = bindings.len();
            bindings.sort_unstable();
            bindings.dedup();
            assert_eq!(bindings.len(), declared, "{name}: a binding number is declared twice");
            for (module_name, struct_name, rust_size) in UNIFORMS {
                if *module_name != name {
                    continue;
                }
                let span = module
                    .types
                    .iter()
                    .find(|(_, t)| t.name.as_deref() == Some(*struct_name))
                    .map(|(_, t)| t.inner.size(module.to_ctx()))
                    .unwrap_or_else(|| panic!("{name}: no struct {struct_name}"));
                assert_eq!(
                    span as usize, *rust_size,
                    "{name}: {struct_name} and its Rust twin differ in size"
                );
            }
            for ep in &module.entry_points {
                let size = if name == "scan" { 256 } else { crate::WORKGROUP_SIZE };
                assert_eq!(ep.workgroup_size, [size, 1, 1], "{name}::{}", ep.name);
            }
        }
    }
}
