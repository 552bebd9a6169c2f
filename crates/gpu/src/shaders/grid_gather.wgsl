// Neighbour search, pass 5: positions (and their payload in w) in cell order.
@group(0) @binding(0) var<uniform> grid: Grid;
@group(0) @binding(1) var<storage, read> position: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> sorted_index: array<u32>;
@group(0) @binding(3) var<storage, read_write> sorted_position: array<vec4<f32>>;

@compute @workgroup_size(WORKGROUP_SIZE)
fn gather_positions(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                    @builtin(local_invocation_index) lid: u32) {
    let k = linear_index(wg, nwg, lid, WORKGROUP_SIZE);
    if (k >= grid.dims.w) {
        return;
    }
    sorted_position[k] = position[sorted_index[k]];
}
