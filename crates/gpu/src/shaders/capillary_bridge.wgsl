// The capillary bridge between grains and between grains and wall particles: the twin of the
// term `capillary.bridge` (capillary::term::CapillaryBridge::accumulate; formulas of
// capillary::rabinovich, capillary::rupture and capillary::bezier). Paper eq. 1–7 with
// ERRATA 1–7: F_k1 = Γ(S) F_Rabinovich(H; R, V_lb, θ) n̂ for H < d_rup, N.

// curve: γ0, S_mc, γ_mc, γ_sat (Γ in N/m); geometry: contact angle θ (rad), bridge volume
// fraction of (2R)³, d_rup / R (derived once in Rust from capillary::rupture), the reach
// between grains (m); flags: grains, walls (0/1), saturation dependent (0/1).
struct Bridge {
    curve: vec4<f32>,
    geometry: vec4<f32>,
    flags: vec4<u32>,
}

const PI: f32 = 3.14159265358979;

@group(0) @binding(0) var<uniform> params: Bridge;
// @grid soil 1 2 3 4
// @grid wall 5 6 7
// xyz: position in the frame (m), w: radius (m)
@group(0) @binding(8) var<storage, read> position: array<vec4<f32>>;
@group(0) @binding(9) var<storage, read> saturation: array<f32>;
@group(0) @binding(10) var<storage, read_write> force: array<vec4<f32>>;

// Twin of capillary::rabinovich::bridge_force: the bridge force along n̂ (N, ≤ 0), the gap
// clamped at 0 (contact value in overlap, ERRATA 3).
fn bridge_force(gap: f32, radius: f32, volume: f32, surface_tension: f32, contact_angle: f32) -> f32 {
    let h = max(gap, 0.0);
    // filling_depth
    let a = 2.0 * volume / (PI * radius);
    let depth = a / (h + sqrt(h * h + a));
    let phi = sqrt(depth / radius);
    return -2.0 * PI * surface_tension * radius
        * (cos(contact_angle) / (1.0 + h / depth) + sin(phi) * sin(phi + contact_angle));
}

// Twin of CapillaryBridge::force_on_bridge for radii r1 ≤ r2 (the bridge of the pair from
// capillary::rabinovich::derjaguin_radius and the volume fraction).
fn force_on_bridge(dist: f32, r1: f32, r2: f32, s: f32) -> f32 {
    let radius = 2.0 * r1 * r2 / (r1 + r2);
    let gap = dist - r1 - r2;
    if (gap >= params.geometry.z * radius) {
        return 0.0;
    }
    let gamma = bezier_value(params.curve, s);
    if (gamma == 0.0) {
        return 0.0;
    }
    let volume = params.geometry.y * (2.0 * radius) * (2.0 * radius) * (2.0 * radius);
    return bridge_force(gap, radius, volume, gamma, params.geometry.x);
}

fn saturation_of(i: u32) -> f32 {
    if (params.flags.z == 1u) {
        return saturation[i];
    }
    return 0.0;
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn bridge_forces(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                 @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wg, nwg, lid, WORKGROUP_SIZE);
    if (i >= params.flags.x) {
        return;
    }
    let p = position[i];
    let xi = p.xyz;
    let ri = p.w;
    let si = saturation_of(i);
    var acc = vec3<f32>(0.0);
    {
        let reach = params.geometry.w;
        // @neighbors soil k xi
            let q = soil_sorted[k];
            let d = xi - q.xyz;
            let r2 = dot(d, d);
            let j = soil_sorted_index[k];
            let dist = sqrt(r2);
            if (r2 >= reach * reach || j == i || dist <= 0.0) {
                continue;
            }
            let rj = q.w;
            let s_pair = 0.5 * (si + saturation_of(j));
            acc = acc + d * (force_on_bridge(dist, min(ri, rj), max(ri, rj), s_pair) / dist);
        // @end
    }
    if (params.flags.y == 1u) {
        // range(r_i) = 2 r_i + d_rup(r_i, r_i)
        let reach = ri * (2.0 + params.geometry.z);
        // @neighbors wall k xi
            let d = xi - wall_sorted[k].xyz;
            let r2 = dot(d, d);
            let dist = sqrt(r2);
            if (r2 >= reach * reach || dist <= 0.0) {
                continue;
            }
            acc = acc + d * (force_on_bridge(dist, ri, ri, si) / dist);
        // @end
    }
    force[i] = force[i] + vec4<f32>(acc, 0.0);
}
