// The seepage drag with its exact relaxation (twin of seepage::term::Drag::forces; paper
// eq. 12–13, ERRATA 13, 14 and 16), in four passes:
//   β_k = s_k V_k γ_w (1 − n_k)² / (C_d n_k)    (0 for a dry grain)             grain_beta
//   Λ_i = Σ_k β_k w_ik / m_i,  w_ik = V_i W_ik / A_k                           water_rate
//   F_k = β_k φ(λ_k Δt) (v̄_k − v_k),  λ_k = β_k / m_k + max_{i∈N(k)} Λ_i        grain_drag
//   F_i = −Σ_k F_k w_ik                                                       water_drag
// Forces are added to the water's and the soil's accumulators (N).
//
// With soil sub-steps (twin of seepage::term::DragRelaxation), β_k, Λ_i and the pairs w_ik are
// held from the step's start (`soil_position` is then the grains' positions at the start), and
// in each sub-step of Δt_s:
//   F_k = β_k φ(λ_k Δt_s) (v̄_k + Σ_i w_ik δv_i − v_k)                          grain_drag_substep
//   δv_i ← δv_i − Δt_s Σ_k w_ik F_k / m_i                                      water_drag_substep
// and at the end the water's reaction over the water step Δt_w: F_i = m_i δv_i / Δt_w  water_drag_reaction

// The twin of `coupling::DragUniform`: SI units (m, 1/m³, kg/m³, γ_w in N/m³, dt in s); counts.
struct Drag {
    support_radius: f32,
    kernel_at_zero: f32,
    rest_density: f32,
    unit_weight: f32,
    water_count: u32,
    grain_count: u32,
    pad0: u32,
    pad1: u32,
    dt: f32,
    water_dt: f32,
    pad3: f32,
    pad4: f32,
}

const PI: f32 = 3.14159265358979;

@group(0) @binding(0) var<uniform> params: Drag;
// @grid water 1 2 3 4 // w: mass
// @grid soil 5 6 7 8 // w: radius
@group(0) @binding(9) var<storage, read> water_position: array<vec4<f32>>;    // w: mass
@group(0) @binding(10) var<storage, read> soil_position: array<vec4<f32>>;    // w: radius
@group(0) @binding(11) var<storage, read> soil_velocity: array<vec4<f32>>;    // w: mass
@group(0) @binding(12) var<storage, read> soil_porosity: array<f32>;
@group(0) @binding(13) var<storage, read> soil_water_fraction: array<f32>;
@group(0) @binding(14) var<storage, read> soil_wetted_fraction: array<f32>;
@group(0) @binding(15) var<storage, read> soil_mean_water_velocity: array<vec4<f32>>;
@group(0) @binding(16) var<storage, read> grain_drag_coefficient: array<f32>;
@group(0) @binding(17) var<storage, read_write> beta: array<f32>;
@group(0) @binding(18) var<storage, read_write> water_rate: array<f32>;
@group(0) @binding(19) var<storage, read_write> on_soil: array<vec4<f32>>;
@group(0) @binding(20) var<storage, read_write> water_force: array<vec4<f32>>;
@group(0) @binding(21) var<storage, read_write> soil_force: array<vec4<f32>>;
@group(0) @binding(22) var<storage, read_write> water_velocity_change: array<vec4<f32>>;

// Twin of seepage::formulas::drag_coefficient: V_k γ_w (1 − n)² / (C_d n), N s/m.
fn drag_coefficient(grain_volume: f32, porosity: f32, unit_weight: f32, drag_coefficient: f32) -> f32 {
    let solid = 1.0 - porosity;
    return grain_volume * unit_weight * solid * solid / (drag_coefficient * porosity);
}

// Twin of seepage::formulas::relaxation_factor: (1 − e^{−x})/x, by its series below 0.1 (f32
// would lose the difference 1 − e^{−x} there).
fn relaxation_factor(x: f32) -> f32 {
    if (x < 0.1) {
        return 1.0 - x / 2.0 * (1.0 - x / 3.0 * (1.0 - x / 4.0 * (1.0 - x / 5.0 * (1.0 - x / 6.0))));
    }
    return (1.0 - exp(-x)) / x;
}

// w_ik = V_i W_ik / A_k: the share of grain k's drag taken by water particle i (mass m_i) at
// squared distance r2.
fn share(mass_i: f32, r2: f32, k: u32) -> f32 {
    let support = params.support_radius;
    return mass_i / params.rest_density * cubic_spline_value(sqrt(r2), support, params.kernel_at_zero) / soil_water_fraction[k];
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn grain_beta(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
              @builtin(local_invocation_index) lid: u32) {
    let k = linear_index(wg, nwg, lid, WORKGROUP_SIZE);
    if (k >= params.grain_count) {
        return;
    }
    var b = 0.0;
    if (soil_water_fraction[k] > 0.0) {
        let r = soil_position[k].w;
        b = soil_wetted_fraction[k]
            * drag_coefficient(4.0 / 3.0 * PI * r * r * r, soil_porosity[k], params.unit_weight, grain_drag_coefficient[k]);
    }
    beta[k] = b;
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn water_drag_rate(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                   @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wg, nwg, lid, WORKGROUP_SIZE);
    if (i >= params.water_count) {
        return;
    }
    let support = params.support_radius;
    let p = water_position[i];
    var rate = 0.0;
    // @neighbors soil m p.xyz
        let d = p.xyz - soil_sorted[m].xyz;
        let r2 = dot(d, d);
        let k = soil_sorted_index[m];
        if (r2 < support * support && beta[k] > 0.0) {
            rate = rate + beta[k] * share(p.w, r2, k);
        }
    // @end
    water_rate[i] = rate / p.w;
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn grain_drag(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
              @builtin(local_invocation_index) lid: u32) {
    let k = linear_index(wg, nwg, lid, WORKGROUP_SIZE);
    if (k >= params.grain_count) {
        return;
    }
    let b = beta[k];
    if (b == 0.0) {
        on_soil[k] = vec4<f32>(0.0);
        return;
    }
    let v = soil_velocity[k];
    let rate = grain_rate(k, soil_position[k].xyz, v.w);
    let f = (soil_mean_water_velocity[k].xyz - v.xyz) * (b * relaxation_factor(rate * params.dt));
    on_soil[k] = vec4<f32>(f, 0.0);
    soil_force[k] = soil_force[k] + vec4<f32>(f, 0.0);
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn water_drag(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
              @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wg, nwg, lid, WORKGROUP_SIZE);
    if (i >= params.water_count) {
        return;
    }
    water_force[i] = water_force[i] + vec4<f32>(reaction_on_water(water_position[i]), 0.0);
}

// The reaction on water particle `p` (position, mass in w) of the drag `on_soil` of its grains:
// −Σ_k f_k · (its share of grain k's drag), N (twin of the CPU drag's reaction sum).
fn reaction_on_water(p: vec4<f32>) -> vec3<f32> {
    let support = params.support_radius;
    var acc = vec3<f32>(0.0);
    // @neighbors soil m p.xyz
        let d = p.xyz - soil_sorted[m].xyz;
        let r2 = dot(d, d);
        let k = soil_sorted_index[m];
        if (r2 < support * support && beta[k] > 0.0) {
            acc = acc - on_soil[k].xyz * share(p.w, r2, k);
        }
    // @end
    return acc;
}

// λ_k = β_k / m_k + max_{i∈N(k)} Λ_i of grain k at `xk` with mass `mass` (twin of Drag::grain_rate).
fn grain_rate(k: u32, xk: vec3<f32>, mass: f32) -> f32 {
    let support = params.support_radius;
    var stiffest = 0.0;
    // @neighbors water m xk
        let d = xk - water_sorted[m].xyz;
        if (dot(d, d) < support * support) {
            stiffest = max(stiffest, water_rate[water_sorted_index[m]]);
        }
    // @end
    return beta[k] / mass + stiffest;
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn grain_drag_substep(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                      @builtin(local_invocation_index) lid: u32) {
    let k = linear_index(wg, nwg, lid, WORKGROUP_SIZE);
    if (k >= params.grain_count) {
        return;
    }
    let b = beta[k];
    if (b == 0.0) {
        on_soil[k] = vec4<f32>(0.0);
        return;
    }
    let support = params.support_radius;
    let xk = soil_position[k].xyz;
    // The mean water velocity as changed by the reactions of the earlier sub-steps.
    var water_velocity = soil_mean_water_velocity[k].xyz;
    // @neighbors water m xk
        let d = xk - water_sorted[m].xyz;
        let r2 = dot(d, d);
        if (r2 < support * support) {
            let i = water_sorted_index[m];
            water_velocity = water_velocity + water_velocity_change[i].xyz * share(water_position[i].w, r2, k);
        }
    // @end
    let v = soil_velocity[k];
    let f = (water_velocity - v.xyz) * (b * relaxation_factor(grain_rate(k, xk, v.w) * params.dt));
    on_soil[k] = vec4<f32>(f, 0.0);
    soil_force[k] = soil_force[k] + vec4<f32>(f, 0.0);
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn water_drag_substep(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                      @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wg, nwg, lid, WORKGROUP_SIZE);
    if (i >= params.water_count) {
        return;
    }
    let p = water_position[i];
    water_velocity_change[i] = water_velocity_change[i] + vec4<f32>(reaction_on_water(p) * (params.dt / p.w), 0.0);
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn water_drag_reaction(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                       @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wg, nwg, lid, WORKGROUP_SIZE);
    if (i >= params.water_count) {
        return;
    }
    let reaction = water_velocity_change[i].xyz * (water_position[i].w / params.water_dt);
    water_force[i] = water_force[i] + vec4<f32>(reaction, 0.0);
}
