// Neighbour counts: for every query point, the particles of `grid` within `radius`. Used by
// the parity tests of the grid (the CPU twin: loam_base::NeighborGrid::for_each_neighbor).
struct Query {
    radius: f32,
    queries: u32,
    _pad0: u32,
    _pad1: u32,
}

@group(0) @binding(0) var<uniform> query: Query;
// @grid binned 1 2 3
@group(0) @binding(4) var<storage, read> query_position: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read_write> count: array<u32>;

@compute @workgroup_size(WORKGROUP_SIZE)
fn count_neighbors(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                   @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wg, nwg, lid, WORKGROUP_SIZE);
    if (i >= query.queries) {
        return;
    }
    let x = query_position[i].xyz;
    var n = 0u;
    // @neighbors binned k x
        let d = x - binned_sorted[k].xyz;
        if (dot(d, d) < query.radius * query.radius) {
            n = n + 1u;
        }
    // @end
    count[i] = n;
}
