// Locality: the water's arrays put in the order of the last grid's cells (twin of the CPU
// solver's stage 0, which reorders the water along a Morton curve every few steps; here the
// grid's cell order, x fastest), so that neighbours are near each other in memory.
// `order` maps device index → host index and follows the particles.
struct Reorder {
    count: vec4<u32>,   // x: water particles
}

@group(0) @binding(0) var<uniform> params: Reorder;
@group(0) @binding(1) var<storage, read> sorted_index: array<u32>;
@group(0) @binding(2) var<storage, read> position: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> velocity: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read> order: array<u32>;
@group(0) @binding(5) var<storage, read_write> out_position: array<vec4<f32>>;
@group(0) @binding(6) var<storage, read_write> out_velocity: array<vec4<f32>>;
@group(0) @binding(7) var<storage, read_write> out_order: array<u32>;

@compute @workgroup_size(WORKGROUP_SIZE)
fn reorder_water(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                 @builtin(local_invocation_index) lid: u32) {
    let k = linear_index(wg, nwg, lid, WORKGROUP_SIZE);
    if (k >= params.count.x) {
        return;
    }
    let i = sorted_index[k];
    out_position[k] = position[i];
    out_velocity[k] = velocity[i];
    out_order[k] = order[i];
}
