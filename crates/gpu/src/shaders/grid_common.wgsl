// Shared by the neighbour-search kernels and every kernel that queries the grid.
// Twin of loam_base::grid (cell_coords, the CSR layout and the 3 × 3-row scan).

// One uniform grid: `origin_inv.xyz` the origin of the cells in the frame of the uploaded
// positions (m), `origin_inv.w` the inverse cell side (1/m); `dims.xyz` the cell counts,
// `dims.w` the number of binned particles.
struct Grid {
    origin_inv: vec4<f32>,
    dims: vec4<u32>,
}

// Twin of loam_base::grid::cell_coords: the cell of a point, clamped into the grid.
fn cell_coords(x: vec3<f32>, grid: Grid) -> vec3<u32> {
    let c = floor((x - grid.origin_inv.xyz) * grid.origin_inv.w);
    let top = vec3<f32>(grid.dims.xyz - vec3<u32>(1u));
    return vec3<u32>(clamp(c, vec3<f32>(0.0), top));
}

fn cell_index(c: vec3<u32>, grid: Grid) -> u32 {
    return c.x + grid.dims.x * (c.y + grid.dims.y * c.z);
}

// The linear index of an invocation in a 1D or 2D dispatch of `size`-wide workgroups.
fn linear_index(wg: vec3<u32>, nwg: vec3<u32>, lid: u32, size: u32) -> u32 {
    return (wg.x + wg.y * nwg.x) * size + lid;
}

// A non-negative f32 (or NaN) as bits that order like the value, for atomicMax reductions:
// every NaN maps above +∞ (NaN patterns may carry the sign bit), so a non-finite state shows
// as a maximum ≥ 0x7f800000.
fn as_ordered(x: f32) -> u32 {
    if (!(x <= 3.4e38)) {
        return 0x7fffffffu;
    }
    return bitcast<u32>(x);
}
