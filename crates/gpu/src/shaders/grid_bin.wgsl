// Neighbour search, pass 1: the cell of every particle and the per-cell counts (atomics).
@group(0) @binding(0) var<uniform> grid: Grid;
@group(0) @binding(1) var<storage, read> position: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> cell_of: array<u32>;
@group(0) @binding(3) var<storage, read_write> counts: array<atomic<u32>>;

@compute @workgroup_size(WORKGROUP_SIZE)
fn bin_particles(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                 @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wg, nwg, lid, WORKGROUP_SIZE);
    if (i >= grid.dims.w) {
        return;
    }
    let c = cell_index(cell_coords(position[i].xyz, grid), grid);
    cell_of[i] = c;
    atomicAdd(&counts[c], 1u);
}
