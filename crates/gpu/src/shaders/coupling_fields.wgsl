// The water–soil coupling fields (twin of seepage::fields::update_coupling_fields, paper
// eq. 9–11, ERRATA 8 and 15), with the superficial or intrinsic pore model's saturation (the
// intrinsic model's smoothed porosity for the equation of state is not on the GPU).
//
//   φ_i = Σ_k V_k W_ik,  n_i = clamp(1 − φ_i, n_min, 1)                       (eq. 10)
//   A_k = Σ_j V_j W_kj,  n_k = clamp(Σ_j n_j V_j W_kj / A_k, n_min, 1)          (eq. 11)
//   v̄_k = Σ_j v_j V_j W_kj / A_k                                               (eq. 9)
//   S_k = saturation(n_k A_k (superficial) or A_k, n_k), remembered as its maximum
// A dry grain (A_k = 0): n_k from the soil alone, v̄_k = v_k, S_k = 0.

// The twin of `coupling::FieldsUniform`: SI units (m, 1/m³, kg/m³); counts; 0/1 switches.
struct Coupling {
    support_radius: f32,
    kernel_at_zero: f32,
    rest_density: f32,
    min_porosity: f32,
    water_count: u32,
    grain_count: u32,
    superficial: u32,
    remember_wetness: u32,
}

const PI: f32 = 3.14159265358979;

@group(0) @binding(0) var<uniform> params: Coupling;
// @grid water 1 2 3 4 // w: mass
// @grid soil 5 6 7 // w: radius
@group(0) @binding(9) var<storage, read> water_position: array<vec4<f32>>;
@group(0) @binding(10) var<storage, read> water_velocity: array<vec4<f32>>;
@group(0) @binding(11) var<storage, read> soil_position: array<vec4<f32>>;
@group(0) @binding(12) var<storage, read> soil_velocity: array<vec4<f32>>;
@group(0) @binding(13) var<storage, read_write> water_solid_fraction: array<f32>;
@group(0) @binding(14) var<storage, read_write> water_porosity: array<f32>;
@group(0) @binding(15) var<storage, read_write> water_displaced_fraction: array<f32>;
@group(0) @binding(16) var<storage, read_write> soil_water_fraction: array<f32>;
@group(0) @binding(17) var<storage, read_write> soil_porosity: array<f32>;
@group(0) @binding(18) var<storage, read_write> soil_mean_water_velocity: array<vec4<f32>>;
@group(0) @binding(19) var<storage, read_write> soil_saturation: array<f32>;
@group(0) @binding(20) var<storage, read_write> soil_wetted_fraction: array<f32>;
@group(0) @binding(21) var<storage, read_write> saturation_memory: array<f32>;

// Twin of loam_base::sphere_volume (seepage::formulas::grain_volume): 4/3 π r³, m³.
fn grain_volume(radius: f32) -> f32 {
    return 4.0 / 3.0 * PI * radius * radius * radius;
}

// Twin of seepage::formulas::porosity: clamp(1 − φ, n_min, 1).
fn porosity(solid_fraction: f32, min_porosity: f32) -> f32 {
    return clamp(1.0 - solid_fraction, min_porosity, 1.0);
}

// Twin of seepage::formulas::saturation: clamp(water fraction / porosity, 0, 1), 0 when dry.
fn saturation(water_fraction: f32, porosity: f32) -> f32 {
    if (water_fraction <= 0.0) {
        return 0.0;
    } else if (porosity <= 0.0) {
        return 1.0;
    }
    return clamp(water_fraction / porosity, 0.0, 1.0);
}

// Σ_k V_k W(|x − x_k|) over the grains.
fn solid_fraction_at(x: vec3<f32>) -> f32 {
    let support = params.support_radius;
    var phi = 0.0;
    // @neighbors soil k x
        let q = soil_sorted[k];
        let d = x - q.xyz;
        let r2 = dot(d, d);
        if (r2 < support * support) {
            phi = phi + grain_volume(q.w) * cubic_spline_value(sqrt(r2), support, params.kernel_at_zero);
        }
    // @end
    return phi;
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn water_fields(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wg, nwg, lid, WORKGROUP_SIZE);
    if (i >= params.water_count) {
        return;
    }
    let phi = solid_fraction_at(water_position[i].xyz);
    let n = porosity(phi, params.min_porosity);
    water_solid_fraction[i] = phi;
    water_porosity[i] = n;
    water_displaced_fraction[i] = 1.0 - n;
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn grain_fields(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                @builtin(local_invocation_index) lid: u32) {
    let k = linear_index(wg, nwg, lid, WORKGROUP_SIZE);
    if (k >= params.grain_count) {
        return;
    }
    let support = params.support_radius;
    let rho0 = params.rest_density;
    let n_min = params.min_porosity;
    let xk = soil_position[k].xyz;
    var a = 0.0;
    var b = 0.0;
    var c = vec3<f32>(0.0);
    // @neighbors water m xk
        let q = water_sorted[m];
        let d = xk - q.xyz;
        let r2 = dot(d, d);
        if (r2 < support * support) {
            let j = water_sorted_index[m];
            let w = q.w / rho0 * cubic_spline_value(sqrt(r2), support, params.kernel_at_zero);
            a = a + w;
            b = b + water_porosity[j] * w;
            c = c + water_velocity[j].xyz * w;
        }
    // @end
    var n: f32;
    var v: vec3<f32>;
    if (a > 0.0) {
        n = clamp(b / a, n_min, 1.0);
        v = c / a;
    } else {
        n = porosity(solid_fraction_at(xk), n_min);
        v = soil_velocity[k].xyz;
    }
    var pore_water = a;
    if (params.superficial == 1u) {
        pore_water = a * n;
    }
    var s = saturation(pore_water, n);
    soil_wetted_fraction[k] = s;
    if (params.remember_wetness == 1u) {
        s = max(s, saturation_memory[k]);
        saturation_memory[k] = s;
    }
    soil_porosity[k] = n;
    soil_water_fraction[k] = a;
    soil_mean_water_velocity[k] = vec4<f32>(v, 0.0);
    soil_saturation[k] = s;
}
