// Time-step reductions over the water (twin of the maxima in sph_core::wcsph::Wcsph::
// time_step_bounds): the largest |v|² and |F/m + g|², as f32 bit patterns through atomicMax
// (non-negative floats order like their bits; NaN and ∞ land above every finite value, so a
// non-finite state shows as a maximum ≥ 0x7f800000 and the host looks for the particle).
struct Reduce {
    gravity: vec4<f32>,   // xyz: m/s²; w: the number of water particles (as float)
}

@group(0) @binding(0) var<uniform> params: Reduce;
@group(0) @binding(1) var<storage, read> position: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> velocity: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> force: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> maxima: array<atomic<u32>, 2>;

@compute @workgroup_size(WORKGROUP_SIZE)
fn step_maxima(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
               @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wg, nwg, lid, WORKGROUP_SIZE);
    if (i >= u32(params.gravity.w)) {
        return;
    }
    let v = velocity[i].xyz;
    let a = force[i].xyz / position[i].w + params.gravity.xyz;
    atomicMax(&maxima[0], as_ordered(dot(v, v)));
    atomicMax(&maxima[1], as_ordered(dot(a, a)));
}
