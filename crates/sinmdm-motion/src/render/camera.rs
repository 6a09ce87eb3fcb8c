//! The preview camera: an orthographic projection of the Y-up world onto the image plane, set by
//! an azimuth and an elevation, and fitted so that a set of points fills a rectangle of pixels.
//!
//! Conventions: azimuth 0° puts the camera on +Z looking towards −Z (the "front" of a character
//! facing +Z), 90° on +X; positive elevation looks down from above, 90° is a top view. Screen x
//! grows to the right, screen y downwards (pixels); world +Y maps to screen up for every
//! elevation below 90°. Orthographic, so one scale (pixels per metre) holds for every depth.

use glam::{DVec2, DVec3};

/// A viewing direction in degrees.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct View {
    /// Rotation of the camera about +Y, degrees (0: on +Z, 90: on +X).
    pub azimuth_deg: f64,
    /// Angle of the camera above the ground plane, degrees (−90 to 90).
    pub elevation_deg: f64,
}

/// Elevation of the named front and side views: enough to see the ground grid.
const NAMED_ELEVATION_DEG: f64 = 12.0;

impl View {
    /// From +Z, slightly above.
    pub const FRONT: View = View {
        azimuth_deg: 0.0,
        elevation_deg: NAMED_ELEVATION_DEG,
    };
    /// From +X, slightly above.
    pub const SIDE: View = View {
        azimuth_deg: 90.0,
        elevation_deg: NAMED_ELEVATION_DEG,
    };
    /// From straight above (+Z is screen down).
    pub const TOP: View = View {
        azimuth_deg: 0.0,
        elevation_deg: 90.0,
    };

    /// A view from its name: `front`, `side` or `top`.
    pub fn named(name: &str) -> Option<View> {
        match name {
            "front" => Some(View::FRONT),
            "side" => Some(View::SIDE),
            "top" => Some(View::TOP),
            _ => None,
        }
    }

    /// Camera axes `(right, up, forward)`: unit, orthogonal, `forward` pointing into the scene.
    pub fn basis(&self) -> (DVec3, DVec3, DVec3) {
        let az = self.azimuth_deg.to_radians();
        let el = self.elevation_deg.clamp(-90.0, 90.0).to_radians();
        let towards_camera = DVec3::new(az.sin() * el.cos(), el.sin(), az.cos() * el.cos());
        let forward = -towards_camera;
        // Right from the azimuth alone, so the top view (forward ∥ Y) is not degenerate.
        let right = DVec3::new(az.cos(), 0.0, -az.sin());
        let up = right.cross(forward).normalize();
        (right, up, forward)
    }
}

/// Axis-aligned bounds of projected points in view units (metres along right and up).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bounds2 {
    /// Smallest (right, up).
    pub min: DVec2,
    /// Largest (right, up).
    pub max: DVec2,
}

impl Bounds2 {
    /// Bounds that contain nothing yet.
    pub fn empty() -> Bounds2 {
        Bounds2 {
            min: DVec2::splat(f64::INFINITY),
            max: DVec2::splat(f64::NEG_INFINITY),
        }
    }

    /// Grows to contain `p`.
    pub fn add(&mut self, p: DVec2) {
        self.min = self.min.min(p);
        self.max = self.max.max(p);
    }

    /// Grows to contain `other`.
    pub fn union(&mut self, other: &Bounds2) {
        self.min = self.min.min(other.min);
        self.max = self.max.max(other.max);
    }

    /// Width and height, at least `floor` each (a motionless or flat figure still gets a frame).
    pub fn size(&self, floor: f64) -> DVec2 {
        (self.max - self.min).max(DVec2::splat(floor))
    }

    /// The centre.
    pub fn center(&self) -> DVec2 {
        0.5 * (self.min + self.max)
    }

    /// Whether any point was added.
    pub fn is_valid(&self) -> bool {
        self.min.x <= self.max.x && self.min.y <= self.max.y
    }
}

/// Fraction of each image side kept free around the fitted points.
pub const MARGIN: f64 = 0.06;

/// A fitted camera: a view, a scale in pixels per metre and the pixel where a view point lands.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    right: DVec3,
    up: DVec3,
    forward: DVec3,
    /// Pixels per metre.
    pub scale: f64,
    /// View point (metres along right, up) shown at `pixel`.
    pub focus: DVec2,
    /// Pixel (x right, y down) where `focus` lands.
    pub pixel: DVec2,
}

impl Camera {
    /// A camera looking along `view` at `scale` pixels per metre, with view point `focus` shown
    /// at pixel `pixel`.
    pub fn new(view: &View, scale: f64, focus: DVec2, pixel: DVec2) -> Camera {
        let (right, up, forward) = view.basis();
        Camera {
            right,
            up,
            forward,
            scale,
            focus,
            pixel,
        }
    }

    /// The view coordinates (metres along right, up) of a world point.
    pub fn to_view(&self, p: DVec3) -> DVec2 {
        DVec2::new(p.dot(self.right), p.dot(self.up))
    }

    /// Depth of a world point along the viewing direction (larger is farther).
    pub fn depth(&self, p: DVec3) -> f64 {
        p.dot(self.forward)
    }

    /// The pixel of a world point.
    pub fn project(&self, p: DVec3) -> DVec2 {
        let v = self.to_view(p) - self.focus;
        DVec2::new(
            self.pixel.x + self.scale * v.x,
            self.pixel.y - self.scale * v.y,
        )
    }

    /// The camera's forward axis (into the scene).
    pub fn forward(&self) -> DVec3 {
        self.forward
    }
}

/// The largest scale (pixels per metre) at which view bounds of `size` (metres) fit a `w × h`
/// pixel rectangle with [`MARGIN`] on every side.
pub fn fit_scale(size: DVec2, w: f64, h: f64) -> f64 {
    let sx = w * (1.0 - 2.0 * MARGIN) / size.x;
    let sy = h * (1.0 - 2.0 * MARGIN) / size.y;
    sx.min(sy)
}

/// The `(width, height)` of an image that shows view bounds of `size` at height `height` with
/// margins: the width follows the bounds' aspect ratio, clamped to `[0.6, 3]·height`, even.
pub fn auto_width(size: DVec2, height: u32) -> u32 {
    let aspect = (size.x / size.y).clamp(0.6, 3.0);
    let w = (f64::from(height) * aspect).round() as u32;
    (w + 1) & !1
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn named_views_look_where_they_say() {
        let (r, u, f) = View {
            azimuth_deg: 0.0,
            elevation_deg: 0.0,
        }
        .basis();
        assert!(r.abs_diff_eq(DVec3::X, 1e-12) && u.abs_diff_eq(DVec3::Y, 1e-12));
        assert!(f.abs_diff_eq(-DVec3::Z, 1e-12));
        let (r, _, f) = View {
            azimuth_deg: 90.0,
            elevation_deg: 0.0,
        }
        .basis();
        assert!(r.abs_diff_eq(-DVec3::Z, 1e-12) && f.abs_diff_eq(-DVec3::X, 1e-12));
        // Top view: looking down, +Z towards the bottom of the screen.
        let (r, u, f) = View::TOP.basis();
        assert!(f.abs_diff_eq(-DVec3::Y, 1e-12) && r.abs_diff_eq(DVec3::X, 1e-12));
        assert!(u.abs_diff_eq(-DVec3::Z, 1e-12));
        // Elevated views keep world up pointing up on screen.
        for az in [0.0, 37.0, 90.0, 200.0] {
            let (r, u, f) = View {
                azimuth_deg: az,
                elevation_deg: 30.0,
            }
            .basis();
            assert!(u.y > 0.8, "up {u}");
            assert!(r.dot(u).abs() < 1e-12 && r.dot(f).abs() < 1e-12 && u.dot(f).abs() < 1e-12);
        }
    }

    #[test]
    fn projection_puts_up_at_the_top_and_fits() {
        let cam = Camera::new(&View::FRONT, 100.0, DVec2::ZERO, DVec2::new(50.0, 50.0));
        let head = cam.project(DVec3::new(0.0, 1.0, 0.0));
        let foot = cam.project(DVec3::ZERO);
        assert!(head.y < foot.y - 90.0, "head {head} foot {foot}");
        let s = fit_scale(DVec2::new(1.0, 2.0), 200.0, 200.0);
        assert!((s - 200.0 * (1.0 - 2.0 * MARGIN) / 2.0).abs() < 1e-9);
        assert_eq!(auto_width(DVec2::new(1.0, 2.0), 300), 180);
        assert_eq!(auto_width(DVec2::new(10.0, 1.0), 100), 300);
    }
}
