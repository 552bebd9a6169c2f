// The two pressure solves of divergence-free SPH ([Bender 2017] Algorithms 2 and 3) with
// [Akinci 2012] walls: the twins of sph_core::dfsph (`factor`, `density_rate`,
// `pressure_acceleration`, `PressureSolver::{solve_density, solve_divergence}`). The CPU builds
// neighbour lists once per step; here each pass walks the grid (the positions do not move
// during the solves, so both see the same neighbours).
//
//   α_i = ρ_i / (|Σ_j m_j∇W_ij + Σ_b Ψ_b∇W_ib|² + Σ_j |m_j∇W_ij|²)       m⁵/kg (eq. 11)
//   Dρ_i/Dt = Σ_j m_j (v_i − v_j)·∇W_ij + Σ_b Ψ_b v_i·∇W_ib             kg/(m³ s)
//   a_i = −Σ_j m_j (κ_i/ρ_i + κ_j/ρ_j) ∇W_ij − Σ_b Ψ_b (κ_i/ρ_i) ∇W_ib  m/s²
//
// with Ψ_b = ρ0 V_b. The host runs `factors` once per step, then per solve `warm_start` (κ from
// the memory where the particle is compressed now, or 0) and `apply`, and per iteration
// `stiffness` (sources, κ and one partial sum of the sources per workgroup) and `apply`
// (v += Δt a(κ), Σκ += κ); `finish` stores Σκ × time_power as the next step's memory.

// `kernel`: support R (m), normalisation 8/(π R³) (1/m³), rest density ρ0 (kg/m³), the number
// of water particles (as float); `solve`: Δt (s), time_power (Δt² for the density solve, Δt for
// the divergence solve), the warm start's share (0: none); `flags`: 1 with walls, the neighbour
// count below which the divergence solve leaves a particle out, the solve (0: density, 1:
// divergence); `gravity`: g (m/s²) and the water's step Δt_w (s) of `predict` and `correct`.
struct Dfsph {
    kernel: vec4<f32>,
    solve: vec4<f32>,
    flags: vec4<u32>,
    gravity: vec4<f32>,
}

@group(0) @binding(0) var<uniform> params: Dfsph;
// @grid water 1 2 3 4
// @grid wall 5 6 7
@group(0) @binding(8) var<storage, read> position: array<vec4<f32>>;
@group(0) @binding(9) var<storage, read_write> velocity: array<vec4<f32>>;
@group(0) @binding(10) var<storage, read> density: array<f32>;
@group(0) @binding(11) var<storage, read_write> factor: array<f32>;
@group(0) @binding(12) var<storage, read_write> neighbour_count: array<u32>;
@group(0) @binding(13) var<storage, read_write> kappa: array<f32>;
@group(0) @binding(14) var<storage, read_write> total: array<f32>;
@group(0) @binding(15) var<storage, read_write> memory: array<f32>;
@group(0) @binding(16) var<storage, read_write> partial: array<f32>;
@group(0) @binding(17) var<storage, read> water_velocity: array<vec4<f32>>;
@group(0) @binding(18) var<storage, read_write> force: array<vec4<f32>>;
@group(0) @binding(19) var<storage, read_write> pressure: array<f32>;

var<workgroup> sums: array<f32, WORKGROUP_SIZE>;

fn particles() -> u32 {
    return u32(params.kernel.w);
}

// `m_j ∇W_ij` of the water particle at `k` of the cell-ordered arrays for a particle at `xi`
// (xyz), and w = 1 where it is a neighbour (within the support, not the particle itself).
fn water_term(xi: vec3<f32>, k: u32) -> vec4<f32> {
    let support = params.kernel.x;
    let pj = water_sorted[k];
    let d = xi - pj.xyz;
    let r2 = dot(d, d);
    if (r2 > 0.0 && r2 < support * support) {
        return vec4<f32>(cubic_spline_gradient(d, r2, support, params.kernel.y) * pj.w, 1.0);
    }
    return vec4<f32>(0.0);
}

// `Ψ_b ∇W_ib` (Ψ_b = ρ0 V_b) of the wall particle at `k`, and w = 1 within the support.
fn wall_term(xi: vec3<f32>, k: u32) -> vec4<f32> {
    let support = params.kernel.x;
    let pb = wall_sorted[k];
    let d = xi - pb.xyz;
    let r2 = dot(d, d);
    if (r2 < support * support) {
        return vec4<f32>(cubic_spline_gradient(d, r2, support, params.kernel.y) * (params.kernel.z * pb.w), 1.0);
    }
    return vec4<f32>(0.0);
}

// Twin of sph_core::dfsph::factor (and the neighbour count of Neighbourhoods::neighbour_count).
@compute @workgroup_size(WORKGROUP_SIZE)
fn factors(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
           @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wg, nwg, lid, WORKGROUP_SIZE);
    if (i >= particles()) {
        return;
    }
    let xi = position[i].xyz;
    var sum = vec3<f32>(0.0);
    var squares = 0.0;
    var count = 0u;
    // @neighbors water k xi
        let g = water_term(xi, k);
        sum = sum + g.xyz;
        squares = squares + dot(g.xyz, g.xyz);
        count = count + u32(g.w);
    // @end
    if (params.flags.x == 1u) {
        // @neighbors wall k xi
            let g = wall_term(xi, k);
            sum = sum + g.xyz;
            count = count + u32(g.w);
        // @end
    }
    let rho = density[i];
    let denominator = dot(sum, sum) + squares;
    // Real::EPSILON of the twin, in f32's own.
    if (denominator > 1.1920929e-7 * rho * rho) {
        factor[i] = rho / denominator;
    } else {
        factor[i] = 0.0;
    }
    neighbour_count[i] = count;
}

// Twin of sph_core::dfsph::density_rate.
fn density_rate(i: u32) -> f32 {
    let xi = position[i].xyz;
    let vi = velocity[i].xyz;
    var rate = 0.0;
    // @neighbors water k xi
        let g = water_term(xi, k);
        if (g.w > 0.0) {
            rate = rate + dot(vi - velocity[water_sorted_index[k]].xyz, g.xyz);
        }
    // @end
    if (params.flags.x == 1u) {
        // @neighbors wall k xi
            rate = rate + dot(vi, wall_term(xi, k).xyz);
        // @end
    }
    return rate;
}

// The source of the solve at particle i: the clamped predicted density excess (kg/m³) of the
// constant-density solve, or the clamped density rate (kg/(m³ s)) of the divergence-free solve
// (0 for a particle with too few neighbours). The closures `source` of the twins.
fn source(i: u32) -> f32 {
    let rate = density_rate(i);
    if (params.flags.z == 0u) {
        return max(density[i] + params.solve.x * rate - params.kernel.z, 0.0);
    }
    if (neighbour_count[i] < params.flags.y) {
        return 0.0;
    }
    return max(rate, 0.0);
}

// κ_i = s_i α_i / Δt² (density) or s_i α_i / Δt (divergence): the closures `stiffness`.
fn stiffness_of(i: u32, s: f32) -> f32 {
    let dt = params.solve.x;
    if (params.flags.z == 0u) {
        return s * factor[i] / (dt * dt);
    }
    return s * factor[i] / dt;
}

// One Jacobi iteration's stiffness, and Σ s over this workgroup into `partial` (the error is
// the host's sum of these over the particle count, times its scale).
@compute @workgroup_size(WORKGROUP_SIZE)
fn stiffness(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
             @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wg, nwg, lid, WORKGROUP_SIZE);
    var s = 0.0;
    if (i < particles()) {
        s = source(i);
        kappa[i] = stiffness_of(i, s);
    }
    sums[lid] = s;
    workgroupBarrier();
    for (var stride = WORKGROUP_SIZE / 2u; stride > 0u; stride = stride / 2u) {
        if (lid < stride) {
            sums[lid] = sums[lid] + sums[lid + stride];
        }
        workgroupBarrier();
    }
    if (lid == 0u) {
        partial[wg.x + wg.y * nwg.x] = sums[0];
    }
}

// The warm start of the twin's `iterate`: κ_i = share × memory_i / time_power where the source
// is positive now, else 0 (and 0 everywhere with share 0); the solve's Σκ starts at 0 (the
// `apply` that follows adds this κ).
@compute @workgroup_size(WORKGROUP_SIZE)
fn warm_start(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
              @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wg, nwg, lid, WORKGROUP_SIZE);
    if (i >= particles()) {
        return;
    }
    var k = 0.0;
    if (params.solve.z > 0.0 && source(i) > 0.0) {
        k = params.solve.z * memory[i] / params.solve.y;
    }
    kappa[i] = k;
    total[i] = 0.0;
}

// Twin of the twin's `apply`: v_i += Δt a_i(κ) (sph_core::dfsph::pressure_acceleration), and
// Σκ_i += κ_i.
@compute @workgroup_size(WORKGROUP_SIZE)
fn apply(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
         @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wg, nwg, lid, WORKGROUP_SIZE);
    if (i >= particles()) {
        return;
    }
    let xi = position[i].xyz;
    let own = kappa[i] / density[i];
    var a = vec3<f32>(0.0);
    // @neighbors water k xi
        let g = water_term(xi, k);
        if (g.w > 0.0) {
            let j = water_sorted_index[k];
            a = a - g.xyz * (own + kappa[j] / density[j]);
        }
    // @end
    if (params.flags.x == 1u) {
        // @neighbors wall k xi
            a = a - wall_term(xi, k).xyz * own;
        // @end
    }
    velocity[i] = vec4<f32>(velocity[i].xyz + a * params.solve.x, velocity[i].w);
    total[i] = total[i] + kappa[i];
}

// The memory of the solve for the next step's warm start: Σκ × time_power.
@compute @workgroup_size(WORKGROUP_SIZE)
fn finish(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
          @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wg, nwg, lid, WORKGROUP_SIZE);
    if (i >= particles()) {
        return;
    }
    memory[i] = total[i] * params.solve.y;
}

// v* = v + Δt_w (F/m + g) into `velocity` (the solve's own buffer) from the state's velocity.
@compute @workgroup_size(WORKGROUP_SIZE)
fn predict(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
           @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wg, nwg, lid, WORKGROUP_SIZE);
    if (i >= particles()) {
        return;
    }
    let dt = params.gravity.w;
    let a = force[i].xyz / position[i].w + params.gravity.xyz;
    velocity[i] = vec4<f32>(water_velocity[i].xyz + a * dt, 0.0);
}

// F = m (v* − v)/Δt_w − m g: the force with which symplectic Euler reaches the solved v*.
@compute @workgroup_size(WORKGROUP_SIZE)
fn correct(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
           @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wg, nwg, lid, WORKGROUP_SIZE);
    if (i >= particles()) {
        return;
    }
    let m = position[i].w;
    let dv = velocity[i].xyz - water_velocity[i].xyz;
    force[i] = vec4<f32>(m * dv / params.gravity.w - m * params.gravity.xyz, 0.0);
}

// p_i = κ_i ρ_i with κ_i = memory_i / time_power (Pa): the pressure of the last density solve.
@compute @workgroup_size(WORKGROUP_SIZE)
fn pressure_field(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                  @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wg, nwg, lid, WORKGROUP_SIZE);
    if (i >= particles()) {
        return;
    }
    pressure[i] = memory[i] / params.solve.y * density[i];
}

// The water reordered, new[k] = old[sorted_index[k]]: `kappa` receives the memory in the new
// order (the host copies it back).
@compute @workgroup_size(WORKGROUP_SIZE)
fn permute(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
           @builtin(local_invocation_index) lid: u32) {
    let k = linear_index(wg, nwg, lid, WORKGROUP_SIZE);
    if (k >= particles()) {
        return;
    }
    kappa[k] = memory[water_sorted_index[k]];
}
