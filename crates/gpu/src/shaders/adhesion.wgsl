// Water–soil adhesion (twin of adhesion::term::Adhesion::accumulate; paper eq. 16–17,
// ERRATA 20 and 22):
//   F_i = −m_i Σ_k Γ(S_k) m_k A(|x_ik|) x̂_ik                                  water_adhesion
//   F_k = −Σ_j F_j V_k W_kj / Σ_k' V_k' W_jk'                                  grain_adhesion
// A is the Akinci spline (adhesion::spline::adhesion_spline, 1/m³); Γ in m⁴ kg⁻¹ s⁻².

// The twin of `coupling::AdhesionUniform`: SI units (m, 1/m³, kg/m³, the spline scale in m^-3.25); Γ(S) as (β0, S_mc, β_mc, β_sat); counts.
struct Adhesion {
    support_radius: f32,
    kernel_at_zero: f32,
    rest_density: f32,
    spline_scale: f32,
    curve: vec4<f32>,
    water_count: u32,
    grain_count: u32,
    pad0: u32,
    pad1: u32,
}

const PI: f32 = 3.14159265358979;

@group(0) @binding(0) var<uniform> params: Adhesion;
// @grid water 1 2 3 4 // w: mass
// @grid soil 5 6 7 8 // w: radius
@group(0) @binding(9) var<storage, read> water_position: array<vec4<f32>>;    // w: mass
@group(0) @binding(10) var<storage, read> soil_position: array<vec4<f32>>;    // w: radius
@group(0) @binding(11) var<storage, read> soil_velocity: array<vec4<f32>>;    // w: mass
@group(0) @binding(12) var<storage, read> soil_saturation: array<f32>;
@group(0) @binding(13) var<storage, read> water_solid_fraction: array<f32>;
@group(0) @binding(14) var<storage, read_write> on_water: array<vec4<f32>>;
@group(0) @binding(15) var<storage, read_write> water_force: array<vec4<f32>>;
@group(0) @binding(16) var<storage, read_write> soil_force: array<vec4<f32>>;

// Twin of adhesion::spline::adhesion_spline: A(r), 1/m³; `scale` = 0.007 / h^3.25 from
// adhesion::spline::adhesion_spline_scale, once in Rust (the fourth root as two square roots).
fn adhesion_spline(r: f32, support_radius: f32, scale: f32) -> f32 {
    let h = support_radius;
    if (2.0 * r > h && r <= h) {
        let inner = -4.0 * r * r / h + 6.0 * r - 2.0 * h;
        return scale * sqrt(sqrt(max(inner, 0.0)));
    }
    return 0.0;
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn water_adhesion(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                  @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wg, nwg, lid, WORKGROUP_SIZE);
    if (i >= params.water_count) {
        return;
    }
    let support = params.support_radius;
    let p = water_position[i];
    var acc = vec3<f32>(0.0);
    // @neighbors soil m p.xyz
        let d = p.xyz - soil_sorted[m].xyz;
        let r2 = dot(d, d);
        if (r2 < support * support) {
            let r = sqrt(r2);
            let a = adhesion_spline(r, support, params.spline_scale);
            if (a > 0.0) {
                let k = soil_sorted_index[m];
                acc = acc - d * (bezier_value(params.curve, soil_saturation[k]) * soil_velocity[k].w * a / r);
            }
        }
    // @end
    let f = acc * p.w;
    on_water[i] = vec4<f32>(f, 0.0);
    water_force[i] = water_force[i] + vec4<f32>(f, 0.0);
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn grain_adhesion(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                  @builtin(local_invocation_index) lid: u32) {
    let k = linear_index(wg, nwg, lid, WORKGROUP_SIZE);
    if (k >= params.grain_count) {
        return;
    }
    let support = params.support_radius;
    let p = soil_position[k];
    let vk = 4.0 / 3.0 * PI * p.w * p.w * p.w;
    var acc = vec3<f32>(0.0);
    // @neighbors water m p.xyz
        let d = p.xyz - water_sorted[m].xyz;
        let r2 = dot(d, d);
        if (r2 < support * support) {
            let j = water_sorted_index[m];
            let solid = water_solid_fraction[j];
            if (solid > 0.0) {
                acc = acc - on_water[j].xyz * (vk * cubic_spline_value(sqrt(r2), support, params.kernel_at_zero) / solid);
            }
        }
    // @end
    soil_force[k] = soil_force[k] + vec4<f32>(acc, 0.0);
}
