// SPH density summation with Akinci boundaries and the Tait pressure: the twin of
// sph_core::density::update_fluid_fields (without the porosity of soil; kg/m³ and Pa).
//
//   ρ_i = Σ_j m_j W_ij + ρ0 Σ_b V_b W_ib   (Akinci et al. 2012, eq. 5),   p_i = B((ρ_i/ρ0)^γ − 1)

// `kernel`: support radius R (m), normalisation 8/(π R³) (1/m³), rest density ρ0 (kg/m³),
// Tait stiffness B (Pa); `eos`: factor on negative pressure, then the exponent γ, the number
// of water particles and whether there are walls (1) or not (0), the last two as floats.
struct Fluid {
    kernel: vec4<f32>,
    eos: vec4<f32>,
}

@group(0) @binding(0) var<uniform> fluid: Fluid;
@group(0) @binding(1) var<uniform> water_grid: Grid;
@group(0) @binding(2) var<storage, read> water_cell_start: array<u32>;
@group(0) @binding(3) var<storage, read> water_sorted: array<vec4<f32>>;
@group(0) @binding(4) var<uniform> wall_grid: Grid;
@group(0) @binding(5) var<storage, read> wall_cell_start: array<u32>;
@group(0) @binding(6) var<storage, read> wall_sorted: array<vec4<f32>>;
@group(0) @binding(7) var<storage, read> water_position: array<vec4<f32>>;
@group(0) @binding(8) var<storage, read_write> density: array<f32>;
@group(0) @binding(9) var<storage, read_write> pressure: array<f32>;

// Twin of sph_core::kernel::CubicSpline::value: W(r), 1/m³.
fn cubic_spline_value(r: f32, support_radius: f32, normalisation: f32) -> f32 {
    let q = r / support_radius;
    if (q <= 0.5) {
        return normalisation * (6.0 * q * q * (q - 1.0) + 1.0);
    } else if (q <= 1.0) {
        let s = 1.0 - q;
        return normalisation * 2.0 * s * s * s;
    }
    return 0.0;
}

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

// Σ w W(|x − x_k|) over the particles of one grid within the support (w the payload).
fn kernel_sum_water(x: vec3<f32>) -> f32 {
    let support = fluid.kernel.x;
    let c = cell_coords(x, water_grid);
    let dims = water_grid.dims.xyz;
    let x_lo = select(c.x - 1u, 0u, c.x == 0u);
    let x_hi = min(c.x + 1u, dims.x - 1u);
    var sum = 0.0;
    for (var iz = select(c.z - 1u, 0u, c.z == 0u); iz <= min(c.z + 1u, dims.z - 1u); iz = iz + 1u) {
        for (var iy = select(c.y - 1u, 0u, c.y == 0u); iy <= min(c.y + 1u, dims.y - 1u); iy = iy + 1u) {
            let row = dims.x * (iy + dims.y * iz);
            for (var k = water_cell_start[row + x_lo]; k < water_cell_start[row + x_hi + 1u]; k = k + 1u) {
                let p = water_sorted[k];
                let d = x - p.xyz;
                let r2 = dot(d, d);
                if (r2 < support * support) {
                    sum = sum + p.w * cubic_spline_value(sqrt(r2), support, fluid.kernel.y);
                }
            }
        }
    }
    return sum;
}

fn kernel_sum_walls(x: vec3<f32>) -> f32 {
    let support = fluid.kernel.x;
    let c = cell_coords(x, wall_grid);
    let dims = wall_grid.dims.xyz;
    let x_lo = select(c.x - 1u, 0u, c.x == 0u);
    let x_hi = min(c.x + 1u, dims.x - 1u);
    var sum = 0.0;
    for (var iz = select(c.z - 1u, 0u, c.z == 0u); iz <= min(c.z + 1u, dims.z - 1u); iz = iz + 1u) {
        for (var iy = select(c.y - 1u, 0u, c.y == 0u); iy <= min(c.y + 1u, dims.y - 1u); iy = iy + 1u) {
            let row = dims.x * (iy + dims.y * iz);
            for (var k = wall_cell_start[row + x_lo]; k < wall_cell_start[row + x_hi + 1u]; k = k + 1u) {
                let p = wall_sorted[k];
                let d = x - p.xyz;
                let r2 = dot(d, d);
                if (r2 < support * support) {
                    sum = sum + p.w * cubic_spline_value(sqrt(r2), support, fluid.kernel.y);
                }
            }
        }
    }
    return sum;
}

@compute @workgroup_size(64)
fn update_fluid_fields(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                       @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wg, nwg, lid, 64u);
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
