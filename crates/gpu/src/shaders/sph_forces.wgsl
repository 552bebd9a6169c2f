// Water forces: WCSPH pressure + Monaghan viscosity between water particles and the Akinci
// boundary pressure + friction, per water particle (N); with `flags.y` = 1 (`sph.dfsph`, whose
// pressure comes from its solves) the laminar viscosity between water particles and the walls'
// friction only. Twins:
//   sph_core::wcsph::Wcsph::accumulate        F_i = −m_i Σ_j m_j (p_i/ρ_i² + p_j/ρ_j² + Π_ij) ∇W_ij
//   sph_core::akinci::AkinciBoundary::accumulate  F_i = −m_i Σ_b ρ0 V_b (p_i/ρ_i² + Π_ib) ∇W_ib
//   sph_core::Dfsph::accumulate                F_i = m_i Σ_j m_j χ_ij ∇W_ij (laminar)
//   sph_core::viscosity::{monaghan_pi, laminar_chi}, sph_core::kernel::CubicSpline::{derivative, gradient}

// `kernel`: support R (m), normalisation 8/(π R³) (1/m³), smoothing length ℓ = R/2 (m), speed
// of sound c (m/s); `coef`: α (artificial viscosity), σ/2 (wall friction as α), ρ0 (kg/m³),
// water particle count (as float); `flags.x`: 1 with walls, `flags.y`: 1 for `sph.dfsph` (then
// `coef.x` is its kinematic viscosity ν, m²/s).
struct Forces {
    kernel: vec4<f32>,
    coef: vec4<f32>,
    flags: vec4<u32>,
}

@group(0) @binding(0) var<uniform> params: Forces;
// @grid water 1 2 3 4
// @grid wall 5 6 7
@group(0) @binding(8) var<storage, read> position: array<vec4<f32>>;
@group(0) @binding(9) var<storage, read> velocity: array<vec4<f32>>;
@group(0) @binding(10) var<storage, read> density: array<f32>;
@group(0) @binding(11) var<storage, read> pressure: array<f32>;
@group(0) @binding(12) var<storage, read_write> force: array<vec4<f32>>;

const EPSILON: f32 = 0.01; // sph_core::viscosity::EPSILON

// Twin of sph_core::viscosity::monaghan_pi.
fn monaghan_pi(v_dot_x: f32, r2: f32, smoothing_length: f32, speed_of_sound: f32,
               density_i: f32, density_j: f32, alpha: f32) -> f32 {
    if (v_dot_x >= 0.0) {
        return 0.0;
    }
    let nu = 2.0 * alpha * smoothing_length * speed_of_sound / (density_i + density_j);
    return -nu * v_dot_x / (r2 + EPSILON * smoothing_length * smoothing_length);
}

// Twin of sph_core::viscosity::laminar_chi, m⁵/(kg s²).
fn laminar_chi(v_dot_x: f32, r2: f32, smoothing_length: f32, kinematic_viscosity: f32,
               density_i: f32, density_j: f32) -> f32 {
    let mean_density = 0.5 * (density_i + density_j);
    return 10.0 * kinematic_viscosity * v_dot_x / (mean_density * (r2 + EPSILON * smoothing_length * smoothing_length));
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn water_forces(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wg, nwg, lid, WORKGROUP_SIZE);
    if (i >= u32(params.coef.w)) {
        return;
    }
    let support = params.kernel.x;
    let norm = params.kernel.y;
    let ell = params.kernel.z;
    let c = params.kernel.w;
    let xi = position[i].xyz;
    let mi = position[i].w;
    let vi = velocity[i].xyz;
    let rho_i = density[i];
    let laminar = params.flags.y == 1u;
    var pi_term = 0.0;
    if (!laminar) {
        pi_term = pressure[i] / (rho_i * rho_i);
    }

    // WCSPH (B&T 2007 eq. 6 and 11).
    var acc = vec3<f32>(0.0);
    // @neighbors water k xi
        let pj = water_sorted[k];
        let d = xi - pj.xyz;
        let r2 = dot(d, d);
        if (r2 > 0.0 && r2 < support * support) {
            let j = water_sorted_index[k];
            let rho_j = density[j];
            var coefficient = 0.0;
            if (laminar) {
                coefficient = -laminar_chi(dot(vi - velocity[j].xyz, d), r2, ell, params.coef.x, rho_i, rho_j);
            } else {
                coefficient = pi_term + pressure[j] / (rho_j * rho_j);
            }
            if (!laminar && params.coef.x > 0.0) {
                let v_dot_x = dot(vi - velocity[j].xyz, d);
                coefficient = coefficient + monaghan_pi(v_dot_x, r2, ell, c, rho_i, rho_j, params.coef.x);
            }
            acc = acc - cubic_spline_gradient(d, r2, support, norm) * (pj.w * coefficient);
        }
    // @end

    // Akinci boundary pressure and friction ([Akinci 2012] eq. 10–13).
    if (params.flags.x == 1u) {
        let rho0 = params.coef.z;
        // @neighbors wall k xi
            let pb = wall_sorted[k];
            let d = xi - pb.xyz;
            let r2 = dot(d, d);
            if (r2 < support * support) {
                let psi = rho0 * pb.w;
                var coefficient = pi_term;
                if (params.coef.y > 0.0) {
                    coefficient = coefficient + monaghan_pi(dot(vi, d), r2, ell, c, rho_i, rho_i, params.coef.y);
                }
                acc = acc - cubic_spline_gradient(d, r2, support, norm) * (psi * coefficient);
            }
        // @end
    }
    force[i] = vec4<f32>(acc * mi, 0.0);
}
