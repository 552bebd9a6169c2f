// Neighbour search, pass 3: each particle takes a slot of its cell (atomic cursor, starting at
// the cell's offset). The order within a cell is then made ascending by `grid_sort`.
@group(0) @binding(0) var<uniform> grid: Grid;
@group(0) @binding(1) var<storage, read> cell_of: array<u32>;
@group(0) @binding(2) var<storage, read_write> cursor: array<atomic<u32>>;
@group(0) @binding(3) var<storage, read_write> sorted_index: array<u32>;

@compute @workgroup_size(WORKGROUP_SIZE)
fn scatter_particles(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                     @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wg, nwg, lid, WORKGROUP_SIZE);
    if (i >= grid.dims.w) {
        return;
    }
    let slot = atomicAdd(&cursor[cell_of[i]], 1u);
    sorted_index[slot] = i;
}
