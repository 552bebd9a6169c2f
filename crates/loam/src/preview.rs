//! A preview image per frame: an orthographic point-splat render looking along +y (x to the
//! right, z up), each particle a disc of its radius, nearest particle wins (depth buffer),
//! coloured by material and shaded by depth. Walls are drawn first, faintly, and the water over
//! them (a see-through tank). Enough to see what happened without ParaView.

use loam_base::Vec3;

/// RGB colours.
const WATER: [f32; 3] = [0.15, 0.45, 0.95];
const BOUNDARY: [f32; 3] = [0.86, 0.86, 0.86];
const SOIL: [f32; 3] = [0.62, 0.45, 0.25];
const BACKGROUND: [u8; 3] = [250, 250, 250];

/// An orthographic camera over a domain box.
#[derive(Debug, Clone, Copy)]
pub struct Camera {
    lo: Vec3,
    hi: Vec3,
    /// Pixels per metre.
    pub scale: f64,
    /// Image width and height, px.
    pub size: (u32, u32),
}

impl Camera {
    /// A camera showing the x–z extent of `[lo, hi]` in an image `width` pixels wide.
    pub fn front(lo: Vec3, hi: Vec3, width: u32) -> Self {
        let scale = width as f64 / (hi.x - lo.x);
        let height = (((hi.z - lo.z) * scale).ceil() as u32).max(1);
        Camera {
            lo,
            hi,
            scale,
            size: (width, height),
        }
    }

    /// Pixel coordinates of `x` (column, row from the top).
    pub fn project(&self, x: &Vec3) -> (f64, f64) {
        ((x.x - self.lo.x) * self.scale, (self.hi.z - x.z) * self.scale)
    }
}

/// Renders particles of radius `radius` (m) into an RGB buffer: walls first, then soil and
/// water together with one depth test.
pub fn render(camera: &Camera, water: &[Vec3], soil: &[Vec3], boundary: &[Vec3], radius: f64) -> Vec<u8> {
    let (w, h) = camera.size;
    let mut rgb = vec![0u8; (w * h * 3) as usize];
    for px in rgb.chunks_mut(3) {
        px.copy_from_slice(&BACKGROUND);
    }
    let mut depth = vec![f64::INFINITY; (w * h) as usize];
    let r_px = (radius * camera.scale).max(0.7);
    let depth_span = (camera.hi.y - camera.lo.y).max(1e-12);
    for (k, (points, colour)) in [(boundary, BOUNDARY), (soil, SOIL), (water, WATER)]
        .into_iter()
        .enumerate()
    {
        // The walls have their own depth test; soil and water, drawn over them, share one.
        if k < 2 {
            depth.fill(f64::INFINITY);
        }
        for x in points {
            let (cx, cy) = camera.project(x);
            let shade = (1.0 - 0.5 * ((x.y - camera.lo.y) / depth_span).clamp(0.0, 1.0)) as f32;
            let (x0, x1) = (
                (cx - r_px).floor().max(0.0) as i64,
                (cx + r_px).ceil().min(w as f64 - 1.0) as i64,
            );
            let (y0, y1) = (
                (cy - r_px).floor().max(0.0) as i64,
                (cy + r_px).ceil().min(h as f64 - 1.0) as i64,
            );
            for py in y0..=y1 {
                for pxl in x0..=x1 {
                    let (dx, dy) = (pxl as f64 + 0.5 - cx, py as f64 + 0.5 - cy);
                    if dx * dx + dy * dy > r_px * r_px {
                        continue;
                    }
                    let k = (py as u32 * w + pxl as u32) as usize;
                    if x.y < depth[k] {
                        depth[k] = x.y;
                        for c in 0..3 {
                            rgb[3 * k + c] = (255.0 * colour[c] * shade).round() as u8;
                        }
                    }
                }
            }
        }
    }
    rgb
}

/// Encodes an RGB buffer as PNG.
pub fn png_bytes(size: (u32, u32), rgb: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, size.0, size.1);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut writer = enc.write_header().expect("in-memory PNG header");
        writer.write_image_data(rgb).expect("in-memory PNG data");
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A ball of particles renders as a disc of the ball's radius (plus one particle radius),
    /// centred on the ball's projection. Particles on a lattice of spacing 2r drawn as discs of
    /// radius r cover π/4 of the area they span (touching circles on a square grid).
    #[test]
    fn a_sphere_renders_as_a_disc_of_the_right_size() {
        let (radius, spacing) = (0.3, 0.02);
        let n = (radius / spacing) as i64 + 1;
        let mut pts = Vec::new();
        for i in -n..=n {
            for j in -n..=n {
                for k in -n..=n {
                    let x = Vec3::new(i as f64, j as f64, k as f64) * spacing;
                    if x.norm() <= radius {
                        pts.push(x + Vec3::repeat(0.5));
                    }
                }
            }
        }
        let cam = Camera::front(Vec3::zeros(), Vec3::repeat(1.0), 400);
        let rgb = render(&cam, &pts, &[], &[], 0.5 * spacing);
        let covered: Vec<(f64, f64)> = rgb
            .chunks(3)
            .enumerate()
            .filter(|(_, p)| p != &BACKGROUND)
            .map(|(k, _)| ((k % 400) as f64 + 0.5, (k / 400) as f64 + 0.5))
            .collect();
        let expected_r = (radius + 0.5 * spacing) * cam.scale;
        let area = covered.len() as f64;
        let expected_area = std::f64::consts::PI * expected_r * expected_r;
        let covered_fraction = area / expected_area;
        assert!(
            (covered_fraction / (std::f64::consts::PI / 4.0) - 1.0).abs() < 0.05,
            "covered {covered_fraction}"
        );
        // centred on the projection of the ball's centre
        let (cx, cy) = covered.iter().fold((0.0, 0.0), |a, p| (a.0 + p.0, a.1 + p.1));
        let (cx, cy) = (cx / area, cy / area);
        let (ex, ey) = cam.project(&Vec3::repeat(0.5));
        assert!(
            (cx - ex).abs() < 1.0 && (cy - ey).abs() < 1.0,
            "centre ({cx}, {cy}) vs ({ex}, {ey})"
        );
        // farthest covered pixel from the centre ≈ the disc radius
        let rmax = covered
            .iter()
            .map(|p| ((p.0 - ex).powi(2) + (p.1 - ey).powi(2)).sqrt())
            .fold(0.0, f64::max);
        assert!((rmax - expected_r).abs() < 2.0, "radius {rmax} px vs {expected_r}");
    }
}
