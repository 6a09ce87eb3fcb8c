//! Drawing one frame of a [`Figure`] with a fitted [`Camera`] into a tiny-skia pixmap: ground
//! grid, floor shadows, bones (far to near), joint dots, contact highlights, head, and a time
//! bar along the bottom edge.
//!
//! Conventions: pixels, x right, y down; colours are sRGB bytes (the palette the GIF encoder
//! quantizes to is built from [`INKS`] and [`PAPERS`]). Line widths scale with the figure's
//! on-screen height so that small and large panels look alike.

use super::camera::Camera;
use super::figure::{Figure, Side};
use glam::DVec3;
use tiny_skia::{Color, FillRule, LineCap, Paint, PathBuilder, Pixmap, Rect, Stroke, Transform};

/// An sRGB colour.
pub type Rgb = [u8; 3];

/// Background.
pub const BACKGROUND: Rgb = [247, 246, 242];
/// Ground grid lines.
pub const GRID: Rgb = [210, 210, 203];
/// Bones and dots of the body's centre line.
pub const CENTER: Rgb = [58, 60, 68];
/// Left-side bones.
pub const LEFT: Rgb = [36, 108, 192];
/// Right-side bones.
pub const RIGHT: Rgb = [212, 70, 50];
/// A contact joint while in contact.
pub const CONTACT: Rgb = [30, 170, 90];
/// Dark outline of contact dots.
pub const OUTLINE: Rgb = [25, 25, 25];
/// Fill of the head circle.
pub const HEAD: Rgb = [255, 255, 255];
/// Floor shadows (opaque equivalent over the background).
pub const SHADOW: Rgb = [214, 213, 209];
/// The time bar.
pub const BAR: Rgb = [150, 150, 150];

/// Colours drawn over others (anti-aliased edges blend them with a [`PAPERS`] colour).
pub const INKS: [Rgb; 9] = [
    CENTER, LEFT, RIGHT, CONTACT, OUTLINE, GRID, SHADOW, BAR, HEAD,
];
/// Colours drawn under others.
pub const PAPERS: [Rgb; 4] = [BACKGROUND, GRID, SHADOW, HEAD];

fn paint(c: Rgb) -> Paint<'static> {
    let mut p = Paint::default();
    p.set_color_rgba8(c[0], c[1], c[2], 255);
    p.anti_alias = true;
    p
}

fn stroke(width: f32) -> Stroke {
    Stroke {
        width,
        line_cap: LineCap::Round,
        ..Stroke::default()
    }
}

fn side_color(side: Side) -> Rgb {
    match side {
        Side::Center => CENTER,
        Side::Left => LEFT,
        Side::Right => RIGHT,
    }
}

/// A "nice" grid spacing near `target` metres: 1, 2, 2.5 or 5 times a power of ten.
pub fn grid_spacing(target: f64) -> f64 {
    let target = target.max(1e-6);
    let p = 10f64.powf(target.log10().floor());
    [1.0, 2.0, 2.5, 5.0, 10.0]
        .iter()
        .map(|m| m * p)
        .min_by(|a, b| (a - target).abs().total_cmp(&(b - target).abs()))
        .unwrap_or(p)
}

/// Ground area `(x_min, x_max, z_min, z_max)` of a figure: its footprint over all frames with a
/// border of one body height, snapped to the grid spacing.
pub fn ground_area(fig: &Figure, spacing: f64) -> (f64, f64, f64, f64) {
    let (mut x0, mut x1, mut z0, mut z1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for p in fig.points.iter().flatten() {
        x0 = x0.min(p.x);
        x1 = x1.max(p.x);
        z0 = z0.min(p.z);
        z1 = z1.max(p.z);
    }
    if !x0.is_finite() {
        return (-1.0, 1.0, -1.0, 1.0);
    }
    let b = fig.height;
    let snap_down = |v: f64| (v / spacing).floor() * spacing;
    let snap_up = |v: f64| (v / spacing).ceil() * spacing;
    (
        snap_down(x0 - b),
        snap_up(x1 + b),
        snap_down(z0 - b),
        snap_up(z1 + b),
    )
}

/// Sizes of one panel's strokes, pixels.
#[derive(Clone, Copy, Debug)]
pub struct Strokes {
    /// Bone width.
    pub bone: f32,
    /// Joint dot radius.
    pub dot: f32,
    /// Contact dot radius.
    pub contact: f32,
}

impl Strokes {
    /// Widths for a figure of `height_px` on screen.
    pub fn for_height(height_px: f64) -> Strokes {
        let bone = (height_px * 0.014).clamp(1.5, 7.0) as f32;
        Strokes {
            bone,
            dot: 0.8 * bone,
            contact: 1.6 * bone,
        }
    }
}

/// Draws frame `f` of `fig` seen by `cam` onto `pm`; `progress` (0 to 1) fills the time bar.
pub fn draw_frame(pm: &mut Pixmap, fig: &Figure, f: usize, cam: &Camera, progress: f64) {
    pm.fill(Color::from_rgba8(
        BACKGROUND[0],
        BACKGROUND[1],
        BACKGROUND[2],
        255,
    ));
    let strokes = Strokes::for_height(cam.scale * fig.height);
    let id = Transform::identity();
    let pts = &fig.points[f];
    let px = |p: DVec3| {
        let v = cam.project(p);
        (v.x as f32, v.y as f32)
    };

    // Ground grid on the floor plane.
    let spacing = grid_spacing(fig.height / 3.0);
    let (x0, x1, z0, z1) = ground_area(fig, spacing);
    let mut pb = PathBuilder::new();
    let lines_x = ((x1 - x0) / spacing).round() as i64;
    let lines_z = ((z1 - z0) / spacing).round() as i64;
    for i in 0..=lines_x {
        let x = x0 + i as f64 * spacing;
        let (a, b) = (
            px(DVec3::new(x, fig.floor, z0)),
            px(DVec3::new(x, fig.floor, z1)),
        );
        pb.move_to(a.0, a.1);
        pb.line_to(b.0, b.1);
    }
    for i in 0..=lines_z {
        let z = z0 + i as f64 * spacing;
        let (a, b) = (
            px(DVec3::new(x0, fig.floor, z)),
            px(DVec3::new(x1, fig.floor, z)),
        );
        pb.move_to(a.0, a.1);
        pb.line_to(b.0, b.1);
    }
    if let Some(path) = pb.finish() {
        pm.stroke_path(&path, &paint(GRID), &stroke(1.0), id, None);
    }

    // Shadows: the bones flattened onto the floor.
    let mut pb = PathBuilder::new();
    for bone in &fig.bones {
        let flat = |p: DVec3| DVec3::new(p.x, fig.floor, p.z);
        let (a, b) = (px(flat(pts[bone.from])), px(flat(pts[bone.to])));
        pb.move_to(a.0, a.1);
        pb.line_to(b.0, b.1);
    }
    if let Some(path) = pb.finish() {
        pm.stroke_path(&path, &paint(SHADOW), &stroke(strokes.bone), id, None);
    }

    // Bones, farthest first so that near limbs cover far ones.
    let mut order: Vec<usize> = (0..fig.bones.len()).collect();
    let depth = |i: usize| {
        let b = &fig.bones[i];
        cam.depth(0.5 * (pts[b.from] + pts[b.to]))
    };
    order.sort_by(|&a, &b| depth(b).total_cmp(&depth(a)));
    for &i in &order {
        let bone = &fig.bones[i];
        let (a, b) = (px(pts[bone.from]), px(pts[bone.to]));
        let mut pb = PathBuilder::new();
        pb.move_to(a.0, a.1);
        // Nudged so that a zero-length bone still draws its round cap.
        pb.line_to(b.0 + 1e-3, b.1);
        if let Some(path) = pb.finish() {
            pm.stroke_path(
                &path,
                &paint(side_color(bone.side)),
                &stroke(strokes.bone),
                id,
                None,
            );
        }
    }

    // Joint dots (End Sites are line ends, not joints).
    let mut dots: Vec<usize> = (0..fig.joints.min(pts.len())).collect();
    dots.sort_by(|&a, &b| cam.depth(pts[b]).total_cmp(&cam.depth(pts[a])));
    for j in dots {
        let (x, y) = px(pts[j]);
        if let Some(path) = PathBuilder::from_circle(x, y, strokes.dot) {
            pm.fill_path(
                &path,
                &paint(side_color(fig.sides[j])),
                FillRule::Winding,
                id,
                None,
            );
        }
    }

    // Head.
    if let Some(head) = fig.head {
        let h = pts[head.joint];
        let (center, radius) = match head.tip {
            Some(t) => {
                let tip = pts[t];
                let r = (0.55 * (tip - h).length()).clamp(0.05 * fig.height, 0.07 * fig.height);
                (0.5 * (h + tip), r)
            }
            None => (h, 0.06 * fig.height),
        };
        let (x, y) = px(center);
        let r = (radius * cam.scale) as f32;
        if let Some(path) = PathBuilder::from_circle(x, y, r) {
            pm.fill_path(&path, &paint(HEAD), FillRule::Winding, id, None);
            pm.stroke_path(&path, &paint(CENTER), &stroke(0.8 * strokes.bone), id, None);
        }
    }

    // Contacts on top of everything.
    if let Some(labels) = fig.in_contact.get(f) {
        for (k, &on) in labels.iter().enumerate() {
            if !on {
                continue;
            }
            let (x, y) = px(pts[fig.contacts[k]]);
            if let Some(path) = PathBuilder::from_circle(x, y, strokes.contact) {
                pm.fill_path(&path, &paint(CONTACT), FillRule::Winding, id, None);
                pm.stroke_path(&path, &paint(OUTLINE), &stroke(1.0), id, None);
            }
        }
    }

    // Time bar.
    let (w, h) = (pm.width() as f32, pm.height() as f32);
    let bar_h = (h * 0.012).clamp(2.0, 5.0);
    let filled = (progress.clamp(0.0, 1.0) as f32 * w).max(1.0);
    if let Some(rect) = Rect::from_xywh(0.0, h - bar_h, filled, bar_h) {
        pm.fill_rect(rect, &paint(BAR), id, None);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nice_grid_spacings() {
        assert_eq!(grid_spacing(0.57), 0.5);
        assert_eq!(grid_spacing(0.21), 0.2);
        assert_eq!(grid_spacing(3.4), 2.5);
        assert_eq!(grid_spacing(8.0), 10.0);
    }
}
