// DEM contact between grains and between grains and wall particles: the twin of the term
// `dem.contact` (dem_core::term::DemContact, its `contact`, `advance_spring` and
// `for_each_contact`; formulas of dem_core::contact). Forces in N, torques in N m.
//
// For a pair with n̂ = x̂_ij, overlap δ = r_i + r_j − |x_ij| and v the contact-point velocity:
//   F_n = max(0, F_elastic(δ) − c_n (v·n̂)),  F_t = cap(−k_t ξ − c_t v_t, |F_n| tan φ),
//   τ_i = M_r − r_i n̂ × F_t,  M_r = cap(−k_r θ_r, μ_r R* F_n)   ([Ai 2011])
// Each grain keeps its own copy of each contact's history (springs ξ, θ_r) as seen from
// itself, in `slots` slots keyed by the partner's id (WALL | b for wall particle b); every
// quantity flips sign exactly under i ↔ j, so the two copies of a pair stay exact opposites,
// as the CPU's one copy per pair seen from the lower id.

// material: E (Pa), E* (Pa), damping ratio ζ, k_t/k_n; friction: tan φ, μ_r, r_max (m), Δt (s);
// flags: law (0 linear, 1 Hertz), rotation (0/1), grains, walls present (0/1); slots.x: slots
// per grain.
struct Contact {
    material: vec4<f32>,
    friction: vec4<f32>,
    flags: vec4<u32>,
    slots: vec4<u32>,
}

const WALL: u32 = 0x80000000u;
const EMPTY: u32 = 0xffffffffu;

@group(0) @binding(0) var<uniform> params: Contact;
// @grid soil 1 2 3 4
// @grid wall 5 6 7 8
// xyz: position in the frame (m), w: radius (m)
@group(0) @binding(9) var<storage, read> position: array<vec4<f32>>;
// xyz: velocity (m/s), w: mass (kg)
@group(0) @binding(10) var<storage, read> velocity: array<vec4<f32>>;
// xyz: angular velocity (rad/s), w: the grain's id (bits)
@group(0) @binding(11) var<storage, read> spin: array<vec4<f32>>;
@group(0) @binding(12) var<storage, read> history_key: array<u32>;
// two per slot: the sliding spring ξ (m), then the rolling spring θ_r (rad)
@group(0) @binding(13) var<storage, read> history_spring: array<vec4<f32>>;
@group(0) @binding(14) var<storage, read_write> force: array<vec4<f32>>;
@group(0) @binding(15) var<storage, read_write> torque: array<vec4<f32>>;
@group(0) @binding(16) var<storage, read_write> next_key: array<u32>;
@group(0) @binding(17) var<storage, read_write> next_spring: array<vec4<f32>>;
// x: the largest number of contacts of one grain beyond the slots (0: none)
@group(0) @binding(18) var<storage, read_write> overflow: array<atomic<u32>, 4>;

struct Evaluated {
    force: vec3<f32>,
    tangential_force: vec3<f32>,
    normal_force: f32,
    normal: vec3<f32>,
    tangential_velocity: vec3<f32>,
    tangential_stiffness: f32,
    rolling_torque: vec3<f32>,
    rolling_velocity: vec3<f32>,
    rolling_stiffness: f32,
    rolling_limit: f32,
}

// Twin of dem_core::contact::effective_radius (a wall particle acts as a grain of the same
// radius, so its pair has R* = r/2) and effective_mass (a wall: infinite mass, m* = m_i).
fn effective_radius(r1: f32, r2: f32) -> f32 {
    return r1 * r2 / (r1 + r2);
}

fn effective_mass(m1: f32, m2: f32, wall: bool) -> f32 {
    if (wall) {
        return m1;
    }
    return m1 * m2 / (m1 + m2);
}

// Twin of dem_core::contact::coulomb_cap: `tangential` scaled down to |F_n| tan φ.
fn coulomb_cap(tangential: vec3<f32>, normal_force: f32, tan_friction: f32) -> vec3<f32> {
    let limit = abs(normal_force) * tan_friction;
    let n = length(tangential);
    if (n > limit && n > 0.0) {
        return tangential * (limit / n);
    }
    return tangential;
}

// Twin of DemContact::contact (`hist_slide`, `hist_roll`: the history as seen from i).
fn contact(d: vec3<f32>, r2: f32, v_rel: vec3<f32>, w_rel: vec3<f32>, ri: f32, rj: f32, mi: f32, mj: f32,
           wall: bool, hist_slide: vec3<f32>, hist_roll: vec3<f32>) -> Evaluated {
    var c: Evaluated;
    let dist = sqrt(r2);
    let n = d / dist;
    let r_eff = effective_radius(ri, rj);
    let m_eff = effective_mass(mi, mj, wall);
    var elastic: f32;
    var k_n: f32;
    var c_n: f32;
    let overlap = ri + rj - dist;
    if (params.flags.x == 0u) {
        // linear_stiffness, linear_normal_force, linear_damping
        k_n = params.material.x * 2.0 * r_eff;
        elastic = k_n * overlap;
        c_n = 2.0 * params.material.z * sqrt(m_eff * k_n);
    } else {
        // hertz_stiffness, hertz_normal_force, hertz_damping ([Tsuji 1992])
        let e_star = params.material.y;
        k_n = 2.0 * e_star * sqrt(r_eff * overlap);
        elastic = 4.0 / 3.0 * e_star * sqrt(r_eff) * overlap * sqrt(overlap);
        c_n = 2.0 * sqrt(5.0 / 6.0) * params.material.z * sqrt(m_eff * k_n);
    }
    let v_n = dot(v_rel, n);
    let normal_force = max(elastic - c_n * v_n, 0.0);
    // tangential_velocity (ERRATA 9)
    let v_t = v_rel - n * dot(v_rel, n);
    let k_t = params.material.w * k_n;
    let c_t = c_n * sqrt(params.material.w);
    let spring = hist_slide - n * dot(hist_slide, n);
    let tangential = coulomb_cap(-spring * k_t - v_t * c_t, normal_force, params.friction.x);
    c.rolling_torque = vec3<f32>(0.0);
    c.rolling_velocity = vec3<f32>(0.0);
    c.rolling_stiffness = 0.0;
    c.rolling_limit = 0.0;
    let mu_r = params.friction.y;
    if (mu_r > 0.0 && params.flags.y == 1u) {
        // rolling_stiffness, rolling_torque_limit
        let k_r = 2.25 * k_n * (mu_r * r_eff) * (mu_r * r_eff);
        let limit = mu_r * r_eff * abs(normal_force);
        let roll = hist_roll - n * dot(hist_roll, n);
        c.rolling_torque = coulomb_cap(-roll * k_r, limit, 1.0);
        c.rolling_velocity = w_rel - n * dot(w_rel, n);
        c.rolling_stiffness = k_r;
        c.rolling_limit = limit;
    }
    c.force = n * normal_force + tangential;
    c.tangential_force = tangential;
    c.normal_force = normal_force;
    c.normal = n;
    c.tangential_velocity = v_t;
    c.tangential_stiffness = k_t;
    return c;
}

// Twin of DemContact::advance_spring's inner step: projected on the tangent plane, advanced by
// rate × Δt, shortened to its slip limit.
fn advance_spring(x: vec3<f32>, normal: vec3<f32>, rate: vec3<f32>, stiffness: f32, limit: f32) -> vec3<f32> {
    let next = x - normal * dot(x, normal) + rate * params.friction.w;
    let f = stiffness * length(next);
    if (f > limit && f > 0.0) {
        return next * (limit / f);
    }
    return next;
}

// The history slot of `key` among grain i's, or `slots` when there is none.
fn find_slot(i: u32, key: u32) -> u32 {
    let slots = params.slots.x;
    for (var s = 0u; s < slots; s = s + 1u) {
        let k = history_key[i * slots + s];
        if (k == key) {
            return s;
        }
        if (k == EMPTY) {
            break;
        }
    }
    return slots;
}

// The springs (ξ, θ_r) grain i keeps for the contact `key`, zero for a new contact.
fn history_of(i: u32, key: u32) -> array<vec3<f32>, 2> {
    let slots = params.slots.x;
    let slot = find_slot(i, key);
    if (slot < slots) {
        let k = 2u * (i * slots + slot);
        return array<vec3<f32>, 2>(history_spring[k].xyz, history_spring[k + 1u].xyz);
    }
    return array<vec3<f32>, 2>(vec3<f32>(0.0), vec3<f32>(0.0));
}

// Contact-point velocity (twin of term::contact_velocity): v_i − v_j − spin × n̂.
fn contact_velocity(dv: vec3<f32>, d: vec3<f32>, r2: f32, spin_sum: vec3<f32>) -> vec3<f32> {
    if (params.flags.y == 1u && r2 > 0.0) {
        return dv - cross(spin_sum, d / sqrt(r2));
    }
    return dv;
}

// Visits every contact of grain i (grains, then walls) as for_each_contact does, and either
// sums forces and torques (mode 0) or writes the advanced history (mode 1).
fn visit_contacts(i: u32, mode: u32) {
    let slots = params.slots.x;
    let p = position[i];
    let xi = p.xyz;
    let ri = p.w;
    let vi = velocity[i];
    let si = spin[i];
    let omega_i = si.xyz;
    let r_max = params.friction.z;
    var acc = vec3<f32>(0.0);
    var tau = vec3<f32>(0.0);
    var written = 0u;
    // grains within r_i + r_max
    {
        let reach = ri + r_max;
        // @neighbors soil k xi
            let q = soil_sorted[k];
            let d = xi - q.xyz;
            let r2 = dot(d, d);
            let j = soil_sorted_index[k];
            if (r2 >= reach * reach || j == i) {
                continue;
            }
            let rj = q.w;
            let dist = sqrt(r2);
            if (ri + rj - dist <= 0.0 || dist <= 0.0) {
                continue;
            }
            let sj = spin[j];
            let key = bitcast<u32>(sj.w);
            let vj = velocity[j];
            let h = history_of(i, key);
            let hs = h[0];
            let hr = h[1];
            let v = contact_velocity(vi.xyz - vj.xyz, d, r2, omega_i * ri + sj.xyz * rj);
            let e = contact(d, r2, v, omega_i - sj.xyz, ri, rj, vi.w, vj.w, false, hs, hr);
            if (mode == 0u) {
                acc = acc + e.force;
                tau = tau + e.rolling_torque - cross(e.normal, e.tangential_force) * ri;
            } else {
                write_history(i, &written, key, e, hs, hr);
            }
        // @end
    }
    // wall particles within 2 r_i (walls act as grains of the same radius, infinite mass)
    if (params.flags.w == 1u) {
        let reach = 2.0 * ri;
        // @neighbors wall k xi
            let q = wall_sorted[k];
            let d = xi - q.xyz;
            let r2 = dot(d, d);
            if (r2 >= reach * reach) {
                continue;
            }
            let dist = sqrt(r2);
            if (2.0 * ri - dist <= 0.0 || dist <= 0.0) {
                continue;
            }
            let key = WALL | wall_sorted_index[k];
            let h = history_of(i, key);
            let hs = h[0];
            let hr = h[1];
            let v = contact_velocity(vi.xyz, d, r2, omega_i * ri);
            let e = contact(d, r2, v, omega_i, ri, ri, vi.w, 0.0, true, hs, hr);
            if (mode == 0u) {
                acc = acc + e.force;
                tau = tau + e.rolling_torque - cross(e.normal, e.tangential_force) * ri;
            } else {
                write_history(i, &written, key, e, hs, hr);
            }
        // @end
    }
    if (mode == 0u) {
        force[i] = force[i] + vec4<f32>(acc, 0.0);
        if (params.flags.y == 1u) {
            torque[i] = torque[i] + vec4<f32>(tau, 0.0);
        }
    } else {
        for (var s = written; s < slots; s = s + 1u) {
            next_key[i * slots + s] = EMPTY;
        }
        if (written > slots) {
            atomicMax(&overflow[0], written);
        }
    }
}

// Twin of DemContact::advance_spring: the history of one contact after the step.
fn write_history(i: u32, written: ptr<function, u32>, key: u32, e: Evaluated, hs: vec3<f32>, hr: vec3<f32>) {
    let slots = params.slots.x;
    let s = *written;
    *written = s + 1u;
    if (s >= slots) {
        return;
    }
    let slide = advance_spring(hs, e.normal, e.tangential_velocity, e.tangential_stiffness,
                               e.normal_force * params.friction.x);
    var roll = vec3<f32>(0.0);
    if (e.rolling_stiffness > 0.0) {
        roll = advance_spring(hr, e.normal, e.rolling_velocity, e.rolling_stiffness, e.rolling_limit);
    }
    next_key[i * slots + s] = key;
    next_spring[2u * (i * slots + s)] = vec4<f32>(slide, 0.0);
    next_spring[2u * (i * slots + s) + 1u] = vec4<f32>(roll, 0.0);
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn contact_forces(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                  @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wg, nwg, lid, WORKGROUP_SIZE);
    if (i >= params.flags.z) {
        return;
    }
    visit_contacts(i, 0u);
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn advance_history(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                   @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wg, nwg, lid, WORKGROUP_SIZE);
    if (i >= params.flags.z) {
        return;
    }
    visit_contacts(i, 1u);
}
