// Neighbour counts: for every query point, the particles of `grid` within `radius`. Used by
// the parity tests of the grid (the CPU twin: loam_base::NeighborGrid::for_each_neighbor).
struct Query {
    radius: f32,
    queries: u32,
    _pad0: u32,
    _pad1: u32,
}

@group(0) @binding(0) var<uniform> query: Query;
@group(0) @binding(1) var<uniform> grid: Grid;
@group(0) @binding(2) var<storage, read> cell_start: array<u32>;
@group(0) @binding(3) var<storage, read> sorted_position: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read> query_position: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read_write> count: array<u32>;

@compute @workgroup_size(64)
fn count_neighbors(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                   @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wg, nwg, lid, 64u);
    if (i >= query.queries) {
        return;
    }
    let x = query_position[i].xyz;
    let c = cell_coords(x, grid);
    let dims = grid.dims.xyz;
    let x_lo = select(c.x - 1u, 0u, c.x == 0u);
    let x_hi = min(c.x + 1u, dims.x - 1u);
    var n = 0u;
    for (var iz = select(c.z - 1u, 0u, c.z == 0u); iz <= min(c.z + 1u, dims.z - 1u); iz = iz + 1u) {
        for (var iy = select(c.y - 1u, 0u, c.y == 0u); iy <= min(c.y + 1u, dims.y - 1u); iy = iy + 1u) {
            let row = dims.x * (iy + dims.y * iz);
            for (var k = cell_start[row + x_lo]; k < cell_start[row + x_hi + 1u]; k = k + 1u) {
                let d = x - sorted_position[k].xyz;
                if (dot(d, d) < query.radius * query.radius) {
                    n = n + 1u;
                }
            }
        }
    }
    count[i] = n;
}
