// Buoyancy, the pressure of the water on the grains (twin of seepage::term::Buoyancy::
// accumulate; paper eq. 14–15, ERRATA 18), in three passes:
//   (∇p)_j = ρ_j Σ_i m_i (p_j/ρ_j² + p_i/ρ_i²) ∇W_ji + ρ_j Σ_b ρ0 V_b p_j/ρ_j² ∇W_jb   pressure_gradient
//   F_k = −s_k V_k ⟨∇p⟩_k · cap_k,  ⟨·⟩ the Shepard average with V_j = m_j/ρ_j        grain_buoyancy
//   F_j = −Σ_k F_k V_j W_jk / Σ_i V_i W_ki  (+ the weight of the grain share m_j (1 − n_j)
//   removed, superficial pore model)                                                water_buoyancy

// The twin of `coupling::BuoyancyUniform`: SI units (m, 1/m³, kg/m³, gravity in m/s²); counts; 0/1 switches.
struct Buoyancy {
    support_radius: f32,
    kernel_at_zero: f32,
    rest_density: f32,
    pad0: f32,
    gravity: vec4<f32>,
    water_count: u32,
    grain_count: u32,
    walls: u32,
    superficial: u32,
}

const PI: f32 = 3.14159265358979;

@group(0) @binding(0) var<uniform> params: Buoyancy;
// @grid water 1 2 3 4 // w: mass
// @grid soil 5 6 7 8 // w: radius
// @grid wall 9 10 11 // w: volume
@group(0) @binding(12) var<storage, read> water_position: array<vec4<f32>>;   // w: mass
@group(0) @binding(13) var<storage, read> density: array<f32>;
@group(0) @binding(14) var<storage, read> pressure: array<f32>;
@group(0) @binding(15) var<storage, read> water_solid_fraction: array<f32>;
@group(0) @binding(16) var<storage, read> water_porosity: array<f32>;
@group(0) @binding(17) var<storage, read> soil_position: array<vec4<f32>>;    // w: radius
@group(0) @binding(18) var<storage, read> soil_wetted_fraction: array<f32>;
@group(0) @binding(19) var<storage, read_write> gradient: array<vec4<f32>>;
// xyz: F_k (N), w: Σ_i V_i W_ki
@group(0) @binding(20) var<storage, read_write> per_grain: array<vec4<f32>>;
@group(0) @binding(21) var<storage, read_write> water_force: array<vec4<f32>>;
@group(0) @binding(22) var<storage, read_write> soil_force: array<vec4<f32>>;
@group(0) @binding(23) var<storage, read> water_displaced_fraction: array<f32>;

@compute @workgroup_size(WORKGROUP_SIZE)
fn pressure_gradient(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                     @builtin(local_invocation_index) lid: u32) {
    let j = linear_index(wg, nwg, lid, WORKGROUP_SIZE);
    if (j >= params.water_count) {
        return;
    }
    if (water_solid_fraction[j] <= 0.0) {
        gradient[j] = vec4<f32>(0.0);
        return;
    }
    let support = params.support_radius;
    let xj = water_position[j].xyz;
    let rho_j = density[j];
    let pj = pressure[j] / (rho_j * rho_j);
    var acc = vec3<f32>(0.0);
    // @neighbors water m xj
        let q = water_sorted[m];
        let d = xj - q.xyz;
        let r2 = dot(d, d);
        if (r2 > 0.0 && r2 < support * support) {
            let i = water_sorted_index[m];
            acc = acc + cubic_spline_gradient(d, r2, support, params.kernel_at_zero)
                * (q.w * (pj + pressure[i] / (density[i] * density[i])));
        }
    // @end
    if (params.walls == 1u) {
        // @neighbors wall b xj
            let q = wall_sorted[b];
            let d = xj - q.xyz;
            let r2 = dot(d, d);
            if (r2 < support * support) {
                acc = acc + cubic_spline_gradient(d, r2, support, params.kernel_at_zero) * (params.rest_density * q.w * pj);
            }
        // @end
    }
    gradient[j] = vec4<f32>(acc * rho_j, 0.0);
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn grain_buoyancy(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                  @builtin(local_invocation_index) lid: u32) {
    let k = linear_index(wg, nwg, lid, WORKGROUP_SIZE);
    if (k >= params.grain_count) {
        return;
    }
    let support = params.support_radius;
    let p = soil_position[k];
    var g = vec3<f32>(0.0);
    var w = 0.0;
    var cap = 0.0;
    // @neighbors water m p.xyz
        let q = water_sorted[m];
        let d = p.xyz - q.xyz;
        let r2 = dot(d, d);
        if (r2 < support * support) {
            let j = water_sorted_index[m];
            let wk = q.w / density[j] * cubic_spline_value(sqrt(r2), support, params.kernel_at_zero);
            g = g + gradient[j].xyz * wk;
            w = w + wk;
            // the reaction capped at the clamped solid fraction (see the CPU twin)
            let phi = water_solid_fraction[j];
            var share = 1.0;
            if (phi > 0.0) {
                share = min((1.0 - water_porosity[j]) / phi, 1.0);
            }
            cap = cap + wk * share;
        }
    // @end
    if (w > 0.0) {
        let scale = 4.0 / 3.0 * PI * p.w * p.w * p.w * soil_wetted_fraction[k] * (cap / w);
        let f = -(g / w) * scale;
        per_grain[k] = vec4<f32>(f, w);
        soil_force[k] = soil_force[k] + vec4<f32>(f, 0.0);
    } else {
        per_grain[k] = vec4<f32>(0.0);
    }
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn water_buoyancy(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                  @builtin(local_invocation_index) lid: u32) {
    let j = linear_index(wg, nwg, lid, WORKGROUP_SIZE);
    if (j >= params.water_count) {
        return;
    }
    let support = params.support_radius;
    let p = water_position[j];
    let vj = p.w / density[j];
    var acc = vec3<f32>(0.0);
    // @neighbors soil m p.xyz
        let d = p.xyz - soil_sorted[m].xyz;
        let r2 = dot(d, d);
        if (r2 < support * support) {
            let fk = per_grain[soil_sorted_index[m]];
            if (fk.w > 0.0) {
                acc = acc - fk.xyz * (vj * cubic_spline_value(sqrt(r2), support, params.kernel_at_zero) / fk.w);
            }
        }
    // @end
    if (params.superficial == 1u) {
        acc = acc - params.gravity.xyz * (p.w * water_displaced_fraction[j]);
    }
    water_force[j] = water_force[j] + vec4<f32>(acc, 0.0);
}
