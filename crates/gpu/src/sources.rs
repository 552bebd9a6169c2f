//! How a WGSL module is assembled, and the check of all of them. Each host module declares
//! its own shaders with [`shaders!`] next to its pipelines (its GPU registration: the module's
//! functions, e.g. `wgsl::sph_forces()`, and its uniform structs with their WGSL twins);
//! `every_shader_parses_and_validates` (naga, no adapter needed) checks every one in plain
//! `cargo test`. Each module is the `WORKGROUP_SIZE` header, the shared parts it needs
//! (`grid_common.wgsl`, the cubic spline, Γ(S)) and its own file under `shaders/`.

use crate::grid::{BEZIER, GRID_COMMON, SPH_KERNEL, shader};

/// The prefix sum (its own block size, 256; no shared parts).
pub(crate) const SCAN: &str = include_str!("shaders/scan.wgsl");

/// A module with the grid queries and the cubic spline.
pub(crate) fn with_grid(own: &str) -> String {
    shader(&[GRID_COMMON, SPH_KERNEL, own])
}

/// A coupling module: grid queries, the cubic spline and Γ(S).
pub(crate) fn with_grid_and_curve(own: &str) -> String {
    shader(&[GRID_COMMON, SPH_KERNEL, BEZIER, own])
}

/// The bridge: grid queries and Γ(S), no SPH kernel.
pub(crate) fn with_curve(own: &str) -> String {
    shader(&[GRID_COMMON, BEZIER, own])
}

/// An assembled module with the sizes of its uniform structs' Rust twins (for the naga test).
#[cfg(test)]
pub(crate) struct Assembled {
    /// The file stem under `shaders/`.
    pub name: &'static str,
    /// The assembled WGSL.
    pub source: String,
    /// Each WGSL uniform struct's name with the size of its Rust `#[repr(C)]` twin, bytes.
    pub uniforms: Vec<(&'static str, usize)>,
}

/// Declares a host module's shaders, `name => assembler { "WgslStruct" => RustStruct, … }`:
/// a module `wgsl` with a function per shader (`shaders/NAME.wgsl` assembled by
/// `crate::sources::ASSEMBLER`) and, for the tests, `wgsl::all()` with the uniforms' sizes.
macro_rules! shaders {
    ($($name:ident => $assemble:ident { $($wgsl:literal => $rust:ty),* $(,)? }),* $(,)?) => {
        /// This module's shaders, assembled.
        pub(crate) mod wgsl {
            #[cfg(test)]
            #[allow(unused_imports)]
            use super::*;

            $(
                #[doc = concat!("`shaders/", stringify!($name), ".wgsl`, assembled.")]
                pub(crate) fn $name() -> String {
                    crate::sources::$assemble(include_str!(concat!("shaders/", stringify!($name), ".wgsl")))
                }
            )*

            /// Every shader of this module, with its uniforms.
            #[cfg(test)]
            pub(crate) fn all() -> Vec<crate::sources::Assembled> {
                vec![$(crate::sources::Assembled {
                    name: stringify!($name),
                    source: $name(),
                    uniforms: vec![$(($wgsl, std::mem::size_of::<$rust>())),*],
                }),*]
            }
        }
    };
}
pub(crate) use shaders;

/// Every assembled module of the crate (the prefix sum included).
#[cfg(test)]
fn all() -> Vec<Assembled> {
    let mut all = vec![Assembled {
        name: "scan",
        source: SCAN.to_owned(),
        uniforms: vec![("Scan", std::mem::size_of::<crate::grid::ScanUniform>())],
    }];
    for module in [
        crate::grid::wgsl::all(),
        crate::density::wgsl::all(),
        crate::dfsph::wgsl::all(),
        crate::water::wgsl::all(),
        crate::soil::wgsl::all(),
        crate::coupling::wgsl::all(),
    ] {
        all.extend(module);
    }
    all
}

#[cfg(test)]
mod tests {
    /// Every module the kernels compile parses and validates with naga (wgpu's own shader
    /// compiler), on any machine: no adapter is needed. Also checks that every `@binding`
    /// is declared once per module, that the workgroup size is the Rust one, and that each
    /// uniform struct has the size of its Rust twin (a field added on one side only fails
    /// here, without an adapter).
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
        assert_eq!(
            all.len(),
            files,
            "every kernel file under shaders/ is declared by a host module"
        );
        for super::Assembled { name, source, uniforms } in all {
            let module = naga::front::wgsl::parse_str(&source)
                .unwrap_or_else(|e| panic!("{name}: {}", e.emit_to_string(&source)));
            naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::empty())
                .validate(&module)
                .unwrap_or_else(|e| panic!("{name}: {}", e.emit_to_string(&source)));
            // The grid uniform comes with every `// @grid` expansion (`grid::shader`).
            let mut twins = uniforms;
            let grid = module.types.iter().any(|(_, t)| t.name.as_deref() == Some("Grid"));
            if grid && !twins.iter().any(|(n, _)| *n == "Grid") {
                twins.push(("Grid", std::mem::size_of::<crate::grid::GridUniform>()));
            }
            let mut bindings: Vec<(u32, u32)> = module
                .global_variables
                .iter()
                .filter_map(|(_, v)| v.binding.as_ref().map(|b| (b.group, b.binding)))
                .collect();
            let declared = bindings.len();
            bindings.sort_unstable();
            bindings.dedup();
            assert_eq!(bindings.len(), declared, "{name}: a binding number is declared twice");
            // Every uniform struct the module binds has its Rust twin declared.
            for (_, var) in module.global_variables.iter() {
                if var.space == naga::AddressSpace::Uniform {
                    let ty = module.types[var.ty].name.clone().unwrap_or_default();
                    assert!(
                        twins.iter().any(|(n, _)| *n == ty),
                        "{name}: uniform `{ty}` has no Rust twin in its host module's `shaders!`"
                    );
                }
            }
            for (struct_name, rust_size) in twins {
                let span = module
                    .types
                    .iter()
                    .find(|(_, t)| t.name.as_deref() == Some(struct_name))
                    .map(|(_, t)| t.inner.size(module.to_ctx()))
                    .unwrap_or_else(|| panic!("{name}: no struct {struct_name}"));
                assert_eq!(
                    span as usize, rust_size,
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
