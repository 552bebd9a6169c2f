// Symplectic Euler for the water: v ← v + Δt (F/m + g), x ← x + Δt v (twin of
// solver::integrate). Positions in the upload frame, mass in position.w.
struct Integrate {
    gravity_dt: vec4<f32>,   // xyz: gravity (m/s²), w: Δt (s)
    count: vec4<u32>,        // x: water particles
}

@group(0) @binding(0) var<uniform> params: Integrate;
@group(0) @binding(1) var<storage, read_write> position: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> velocity: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> force: array<vec4<f32>>;

@compute @workgroup_size(WORKGROUP_SIZE)
fn integrate(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
             @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wg, nwg, lid, WORKGROUP_SIZE);
    if (i >= params.count.x) {
        return;
    }
    let dt = params.gravity_dt.w;
    let p = position[i];
    let v = velocity[i].xyz + (force[i].xyz / p.w + params.gravity_dt.xyz) * dt;
    velocity[i] = vec4<f32>(v, 0.0);
    position[i] = vec4<f32>(p.xyz + v * dt, p.w);
}
