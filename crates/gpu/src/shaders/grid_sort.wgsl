// Neighbour search, pass 4: sorts each cell's indices ascending (insertion sort; cells hold a
// few tens of particles), so that the layout is that of the CPU's stable counting sort and sums
// over neighbours run in the same order on every run.
@group(0) @binding(0) var<uniform> grid: Grid;
@group(0) @binding(1) var<storage, read> cell_start: array<u32>;
@group(0) @binding(2) var<storage, read_write> sorted_index: array<u32>;

@compute @workgroup_size(WORKGROUP_SIZE)
fn sort_cells(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
              @builtin(local_invocation_index) lid: u32) {
    let c = linear_index(wg, nwg, lid, WORKGROUP_SIZE);
    if (c >= grid.dims.x * grid.dims.y * grid.dims.z) {
        return;
    }
    let start = cell_start[c];
    let end = cell_start[c + 1u];
    for (var k = start + 1u; k < end; k = k + 1u) {
        let v = sorted_index[k];
        var m = k;
        while (m > start && sorted_index[m - 1u] > v) {
            sorted_index[m] = sorted_index[m - 1u];
            m = m - 1u;
        }
        sorted_index[m] = v;
    }
}
