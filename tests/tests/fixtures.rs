//! Scenes several test modules share.

/// Every term at once: water in a tank over and in half of a bed of grains (WCSPH, Akinci
/// walls, DEM contact with rotation and rolling friction, the capillary bridge with Γ(S),
/// seepage drag, buoyancy and adhesion with the saturation memory), in Example 4's materials.
pub const MIXTURE: &str = r#"
name = "gpu-parity-mixture"
[simulation]
particle_radius = 0.002
end_time = 0.1
fps = 100
domain = { min = [-0.01, -0.01, -0.01], max = [0.07, 0.04, 0.07] }
[solver]
max_dt = 0.001
[water]
rest_density = 1000.0
speed_of_sound = 15.0
[soil]
density = 2700.0
youngs_modulus = 1e5
restitution = 0.3
friction_angle = 0.5
rolling_friction = 0.1
[coupling]
remember_wetness = true
[[terms]]
kind = "sph.wcsph"
viscosity = 0.02
[[terms]]
kind = "sph.akinci_boundary"
friction = 0.1
[[terms]]
kind = "dem.contact"
[[terms]]
kind = "capillary.bridge"
gamma_0 = 0.6
gamma_mc = 1.0
gamma_sat = 0.1
[[terms]]
kind = "seepage.drag"
drag_coefficient = 0.05
[[terms]]
kind = "seepage.buoyancy"
[[terms]]
kind = "adhesion.akinci"
beta_0 = 1.0
beta_mc = 1.2
beta_sat = 0.3
[[bodies]]
name = "water"
material = "water"
shape.box = { min = [0.0, 0.0, 0.0], max = [0.03, 0.03, 0.035] }
[[bodies]]
name = "bed"
material = "soil"
shape.box = { min = [0.0, 0.0, 0.0], max = [0.06, 0.03, 0.014] }
[[bodies]]
name = "tank"
material = "boundary"
shape.box = { min = [0.0, 0.0, 0.0], max = [0.06, 0.03, 0.06], open_top = true }
"#;
