// Symplectic Euler for the soil with rotation: the twin of solver::integrate and
// solver::integrate_rotation: v ← v + Δt (F/m + g), x ← x + Δt v, ω ← ω + Δt τ / (2/5 m r²).
struct Integrate {
    gravity_dt: vec4<f32>,   // xyz: gravity (m/s²), w: Δt (s)
    count: vec4<u32>,        // x: grains
}

@group(0) @binding(0) var<uniform> params: Integrate;
@group(0) @binding(1) var<storage, read_write> position: array<vec4<f32>>;   // w: radius
@group(0) @binding(2) var<storage, read_write> velocity: array<vec4<f32>>;   // w: mass
@group(0) @binding(3) var<storage, read_write> spin: array<vec4<f32>>;       // w: id bits
@group(0) @binding(4) var<storage, read> force: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read> torque: array<vec4<f32>>;

@compute @workgroup_size(WORKGROUP_SIZE)
fn integrate_soil(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                  @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wg, nwg, lid, WORKGROUP_SIZE);
    if (i >= params.count.x) {
        return;
    }
    let dt = params.gravity_dt.w;
    let p = position[i];
    let m = velocity[i].w;
    let v = velocity[i].xyz + (force[i].xyz / m + params.gravity_dt.xyz) * dt;
    velocity[i] = vec4<f32>(v, m);
    position[i] = vec4<f32>(p.xyz + v * dt, p.w);
    let s = spin[i];
    // sphere_inertia, spin_increment
    spin[i] = vec4<f32>(s.xyz + torque[i].xyz * (dt / (0.4 * m * p.w * p.w)), s.w);
}

// The soil's finiteness check before a step (twin of the soil part of the CPU solver's
// check_integration and check_rotation): the largest |v|², |F/m + g|² and |τ/I|² as ordered
// f32 bits (NaN and ∞ above every finite value).
@group(0) @binding(6) var<storage, read_write> maxima: array<atomic<u32>, 4>;

@compute @workgroup_size(WORKGROUP_SIZE)
fn soil_maxima(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
               @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wg, nwg, lid, WORKGROUP_SIZE);
    if (i >= params.count.x) {
        return;
    }
    let v = velocity[i];
    let a = force[i].xyz / v.w + params.gravity_dt.xyz;
    let r = position[i].w;
    let spin_rate = torque[i].xyz / (0.4 * v.w * r * r);
    atomicMax(&maxima[0], as_ordered(dot(v.xyz, v.xyz)));
    atomicMax(&maxima[1], as_ordered(dot(a, a)));
    atomicMax(&maxima[2], as_ordered(dot(spin_rate, spin_rate)));
}

// Soil sub-steps (twin of the CPU's stage 4s, `solver::cpu_substeps`): the forces of the
// water's terms on the grains (buoyancy, adhesion), held over the water step, added to a
// sub-step's own contact and bridge forces: F += F_total − F_own of the step's start.
@group(0) @binding(7) var<storage, read_write> accumulated_force: array<vec4<f32>>;
@group(0) @binding(8) var<storage, read_write> accumulated_torque: array<vec4<f32>>;
@group(0) @binding(9) var<storage, read> own_force: array<vec4<f32>>;
@group(0) @binding(10) var<storage, read> own_torque: array<vec4<f32>>;
@group(0) @binding(11) var<storage, read> total_force: array<vec4<f32>>;
@group(0) @binding(12) var<storage, read> total_torque: array<vec4<f32>>;

@compute @workgroup_size(WORKGROUP_SIZE)
fn add_held_forces(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                   @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wg, nwg, lid, WORKGROUP_SIZE);
    if (i >= params.count.x) {
        return;
    }
    accumulated_force[i] = accumulated_force[i] + (total_force[i] - own_force[i]);
    accumulated_torque[i] = accumulated_torque[i] + (total_torque[i] - own_torque[i]);
}
