// The cubic spline kernel (twins of sph_core::kernel::CubicSpline), support R (m) and
// normalisation 8/(π R³) (1/m³) passed in.

// Twin of CubicSpline::value: W(r), 1/m³.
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

// Twin of CubicSpline::derivative: dW/dr, 1/m⁴.
fn cubic_spline_derivative(r: f32, support_radius: f32, normalisation: f32) -> f32 {
    let q = r / support_radius;
    let scale = normalisation / support_radius;
    if (q <= 0.5) {
        return scale * q * (18.0 * q - 12.0);
    } else if (q <= 1.0) {
        let s = 1.0 - q;
        return -6.0 * scale * s * s;
    }
    return 0.0;
}

// Twin of CubicSpline::gradient: ∇_i W for d = x_i − x_j, zero at d = 0 (1/m⁴).
fn cubic_spline_gradient(d: vec3<f32>, r2: f32, support_radius: f32, normalisation: f32) -> vec3<f32> {
    if (r2 <= 0.0) {
        return vec3<f32>(0.0);
    }
    let r = sqrt(r2);
    return d * (cubic_spline_derivative(r, support_radius, normalisation) / r);
}
