// SPH density summation with Akinci boundaries and the Tait pressure: the twin of
// sph_core::density::update_fluid_fields (without the porosity of soil; kg/m³ and Pa).
//
//   ρ_i = Σ_j m_j W_ij + ρ0 Σ_b V_b W_ib   ([Akinci 2012], eq. 5),   p_i = B((ρ_i/ρ0)^γ − 1)

// `kernel`: support radius R (m), normalisation 8/(π R³) (1/m³), rest density ρ0 (kg/m³),
// Tait stiffness B (Pa); `eos`: factor on negative pressure, then the exponent γ, the number
// of water particles and whether there are walls (1) or not (0), the last two as floats.
struct Fluid {
    kernel: vec4<f32>,
    eos: vec4<f32>,
}

@group(0) @binding(0) var<uniform> fluid: Fluid;
// @grid water 1 2 3
// @grid wall 4 5 6
@group(0) @binding(7) var<storage, read> water_position: array<vec4<f32>>;
@group(0) @binding(8) var<storage, read_write> density: array<f32>;
@group(0) @binding(9) var<storage, read_write> pressure: array<f32>;

// Twin of sph_core::eos::tait_pressure: B((ρ/ρ0)^γ − 1), negative values times `negative_scale`.
fn tait_pressure(density: f32, rest_density: f32, stiffness: f32, exponent: u32, negative_scale: f32) -> f32 {
    let ratio = density / rest_density;
    var power = 1.0;
    for (var k = 0u; k < exponent; k = k + 1u) {
        power = power * ratio;
    }
    let p = stiffness * (power - 1.0);
    if (p < 0.0) {
        return p * negative_scale;
    }
    return p;
}

// Σ w W(|x − x_k|) over the water within the support (w the payload: mass).
fn kernel_sum_water(x: vec3<f32>) -> f32 {
    let support = fluid.kernel.x;
    var sum = 0.0;
    // @neighbors water k x
        let p = water_sorted[k];
        let d = x - p.xyz;
        let r2 = dot(d, d);
        if (r2 < support * support) {
            sum = sum + p.w * cubic_spline_value(sqrt(r2), support, fluid.kernel.y);
        }
    // @end
    return sum;
}

// The same over the wall particles (payload: volume).
fn kernel_sum_walls(x: vec3<f32>) -> f32 {
    let support = fluid.kernel.x;
    var sum = 0.0;
    // @neighbors wall k x
        let p = wall_sorted[k];
        let d = x - p.xyz;
        let r2 = dot(d, d);
        if (r2 < support * support) {
            sum = sum + p.w * cubic_spline_value(sqrt(r2), support, fluid.kernel.y);
        }
    // @end
    return sum;
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn update_fluid_fields(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                       @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wg, nwg, lid, WORKGROUP_SIZE);
    if (i >= u32(fluid.eos.z)) {
        return;
    }
    let x = water_position[i].xyz;
    var rho = kernel_sum_water(x);
    if (fluid.eos.w > 0.5) {
        rho = rho + fluid.kernel.z * kernel_sum_walls(x);
    }
    density[i] = rho;
    pressure[i] = tait_pressure(rho, fluid.kernel.z, fluid.kernel.w, u32(fluid.eos.y), fluid.eos.x);
}
