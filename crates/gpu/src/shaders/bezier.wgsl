// Twin of capillary::bezier::BezierCurve::value: the quadratic Bézier pieces of Γ(S) (paper
// eq. 7, ERRATA 7) with `curve` = (initial, optimum saturation S_mc, optimum, saturated).
fn bezier_value(curve: vec4<f32>, saturation: f32) -> f32 {
    let s = clamp(saturation, 0.0, 1.0);
    let smc = curve.y;
    if (s <= smc) {
        let t = s / smc;
        return curve.z + (1.0 - t) * (1.0 - t) * (curve.x - curve.z);
    }
    let t = (s - smc) / (1.0 - smc);
    return curve.z + t * t * (curve.w - curve.z);
}
