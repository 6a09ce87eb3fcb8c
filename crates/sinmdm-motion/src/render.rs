//! Stick-figure previews of clips, in pure Rust: an animated GIF at the motion's frame rate, or
//! a PNG contact sheet of evenly spaced frames; several clips side by side at one scale.
//!
//! What is drawn ([`draw`]): a ground grid on the lowest point the motion reaches, floor
//! shadows, bones as lines (joint → child and joint → End Site) coloured by body side (left
//! blue, right red, centre grey, from the joint names), joints as dots, a head circle, contact
//! joints as green dots on the frames where they are in contact (labels as in
//! [`crate::contacts`]), and a time bar along the bottom.
//!
//! Cameras ([`camera`]) are orthographic, Y-up, set by a [`View`] (azimuth/elevation; by default
//! side-on to the direction of travel, or three-quarter front for motion in place). A GIF's
//! camera is fitted to the bounding box of the whole motion — fixed, or, when the motion travels
//! so far that a fixed camera would shrink the figure ([`CameraMode::Auto`]), following the root
//! over the ground at a scale fitted to the motion's bounds relative to the root. Contact-sheet
//! cells always follow the root, at one common scale, so the figure fills every cell and the
//! grid shows the travel. In compare mode every clip gets its own panel, all at the same scale.
//!
//! Conventions: clips are metres, Y-up ([`Clip`]); image sizes are pixels; GIF delays are
//! centiseconds, accumulated so that the average rate is exact; GIFs play at the clip's rate,
//! or at a whole fraction of it that does not exceed 50 fps (viewers slow faster GIFs down).

pub mod camera;
pub mod draw;
pub mod figure;
pub mod gif_encode;

pub use camera::View;
pub use figure::{Figure, Side};

use crate::contacts::DEFAULT_CONTACT_SPEED_MPS;
use crate::error::{Error, Result};
use crate::motion::Clip;
use camera::{Bounds2, Camera, auto_width, fit_scale};
use glam::DVec2;
use std::path::Path;
use tiny_skia::{Paint, PathBuilder, Pixmap, PixmapPaint, Stroke, Transform};

/// The fastest GIF rate that viewers play as written (a delay of 2 cs).
pub const MAX_GIF_FPS: f64 = 50.0;
/// Panel height when neither width nor height is given, GIF.
pub const DEFAULT_GIF_HEIGHT: u32 = 320;
/// Cell height when neither width nor height is given, contact sheet.
pub const DEFAULT_CELL_HEIGHT: u32 = 260;
/// The largest image side accepted.
pub const MAX_SIDE: u32 = 8192;

/// With [`CameraMode::Auto`], a GIF follows the root when a fixed camera would show the figure
/// less than this fraction as tall as a following one.
pub const AUTO_FOLLOW_FILL: f64 = 0.7;

/// How an animation's camera moves.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum CameraMode {
    /// [`CameraMode::Fixed`] when the whole motion fits at a useful size (see
    /// [`AUTO_FOLLOW_FILL`]), else [`CameraMode::Follow`].
    #[default]
    Auto,
    /// Fitted once to the bounding box of the whole motion.
    Fixed,
    /// Tracks the root over the ground, fitted to the bounding box of the motion relative to
    /// the root; the grid slides by to show the travel.
    Follow,
}

/// How to render.
#[derive(Clone, Debug, PartialEq)]
pub struct RenderOptions {
    /// The viewing direction; `None` picks one from the motion ([`Figure::auto_view`] of the
    /// first clip).
    pub view: Option<View>,
    /// Total image width, pixels; `None` follows the motion's aspect ratio.
    pub width: Option<u32>,
    /// Total image height, pixels; `None`: [`DEFAULT_GIF_HEIGHT`] per panel, or
    /// [`DEFAULT_CELL_HEIGHT`] per contact-sheet row.
    pub height: Option<u32>,
    /// GIF frame rate; `None` plays every frame of the first clip, or every k-th when the clip
    /// is faster than [`MAX_GIF_FPS`].
    pub fps: Option<f64>,
    /// Contact joints (skeleton indices, applied to every clip); `None` detects them per clip.
    pub contact_joints: Option<Vec<usize>>,
    /// Contact speed threshold, m/s.
    pub contact_speed_mps: f64,
    /// How a GIF's (and a still's) camera moves; contact-sheet cells always follow the root.
    pub camera: CameraMode,
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions {
            view: None,
            width: None,
            height: None,
            fps: None,
            contact_joints: None,
            contact_speed_mps: DEFAULT_CONTACT_SPEED_MPS,
            camera: CameraMode::Auto,
        }
    }
}

/// A rendered RGBA image (opaque).
#[derive(Clone, Debug)]
pub struct Image {
    pixmap: Pixmap,
}

impl Image {
    /// Width in pixels.
    pub fn width(&self) -> u32 {
        self.pixmap.width()
    }

    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.pixmap.height()
    }

    /// RGBA bytes, row-major (opaque, so premultiplied equals straight alpha).
    pub fn rgba(&self) -> &[u8] {
        self.pixmap.data()
    }

    /// The colour of pixel (x, y).
    pub fn pixel(&self, x: u32, y: u32) -> Option<draw::Rgb> {
        self.pixmap
            .pixel(x, y)
            .map(|p| [p.red(), p.green(), p.blue()])
    }

    /// The image as PNG bytes.
    pub fn to_png(&self) -> Result<Vec<u8>> {
        self.pixmap.encode_png().map_err(|e| invalid(e.to_string()))
    }
}

fn invalid(message: impl Into<String>) -> Error {
    Error::Invalid {
        field: "render".into(),
        message: message.into(),
    }
}

/// The figures of the clips, checked.
fn figures(clips: &[&Clip], opts: &RenderOptions) -> Result<Vec<Figure>> {
    if clips.is_empty() {
        return Err(invalid("no clips to render"));
    }
    if !(opts.contact_speed_mps.is_finite() && opts.contact_speed_mps >= 0.0) {
        return Err(invalid(format!(
            "contact speed {} m/s is not a non-negative number",
            opts.contact_speed_mps
        )));
    }
    clips
        .iter()
        .enumerate()
        .map(|(i, c)| {
            if c.poses.is_empty() {
                return Err(invalid(format!("clip {i} has no frames")));
            }
            if !(c.frame_time.is_finite() && c.frame_time > 0.0) {
                return Err(invalid(format!("clip {i} has frame time {}", c.frame_time)));
            }
            let n = c.skeleton.len();
            if c.poses
                .iter()
                .any(|p| p.rotations.len() != n || p.translations.len() != n)
            {
                return Err(invalid(format!(
                    "clip {i} does not have one transform per joint"
                )));
            }
            if c.poses.iter().any(|p| {
                !p.translations.iter().all(|t| t.is_finite())
                    || !p.rotations.iter().all(|q| q.is_finite())
            }) {
                return Err(invalid(format!("clip {i} has non-finite transforms")));
            }
            Ok(Figure::new(
                c,
                opts.contact_joints.as_deref(),
                opts.contact_speed_mps,
            ))
        })
        .collect()
}

fn check_side(name: &str, v: u32) -> Result<u32> {
    if !(16..=MAX_SIDE).contains(&v) {
        return Err(invalid(format!(
            "{name} {v} px is outside 16 to {MAX_SIDE}"
        )));
    }
    Ok(v)
}

/// Panel size for `cols × rows` panels showing view bounds of `size`, from the options.
fn panel_size(
    size: DVec2,
    cols: u32,
    rows: u32,
    opts: &RenderOptions,
    default_h: u32,
) -> Result<(u32, u32)> {
    let aspect = f64::from(auto_width(size, 1000)) / 1000.0;
    let (w, h) = match (opts.width, opts.height) {
        (Some(w), Some(h)) => (
            check_side("width", w)? / cols,
            check_side("height", h)? / rows,
        ),
        (None, Some(h)) => {
            let ph = check_side("height", h)? / rows;
            (auto_width(size, ph), ph)
        }
        (Some(w), None) => {
            let pw = check_side("width", w)? / cols;
            (pw, ((f64::from(pw) / aspect).round() as u32).max(1))
        }
        (None, None) => (auto_width(size, default_h), default_h),
    };
    if w < 8 || h < 8 {
        return Err(invalid(format!(
            "panels of {w}×{h} px are too small to draw in"
        )));
    }
    check_side("width", w * cols)?;
    check_side("height", h * rows)?;
    Ok((w, h))
}

/// A panel's pixels composited onto the canvas at (x, y).
fn blit(canvas: &mut Pixmap, panel: &Pixmap, x: u32, y: u32) {
    canvas.draw_pixmap(
        x as i32,
        y as i32,
        panel.as_ref(),
        &PixmapPaint::default(),
        Transform::identity(),
        None,
    );
}

/// Thin separator lines between `cols × rows` panels of `w × h`.
fn separators(canvas: &mut Pixmap, cols: u32, rows: u32, w: u32, h: u32) {
    let mut pb = PathBuilder::new();
    for c in 1..cols {
        let x = (c * w) as f32;
        pb.move_to(x, 0.0);
        pb.line_to(x, (rows * h) as f32);
    }
    for r in 1..rows {
        let y = (r * h) as f32;
        pb.move_to(0.0, y);
        pb.line_to((cols * w) as f32, y);
    }
    if let Some(path) = pb.finish() {
        let mut paint = Paint::default();
        let c = draw::CENTER;
        paint.set_color_rgba8(c[0], c[1], c[2], 255);
        let stroke = Stroke {
            width: 2.0,
            ..Stroke::default()
        };
        canvas.stroke_path(&path, &paint, &stroke, Transform::identity(), None);
    }
}

/// The cameras of an animation: one panel per figure, all at one common scale.
struct AnimLayout {
    view: View,
    panel: (u32, u32),
    scale: f64,
    /// View-space centre of each figure's bounds (relative to the root when following).
    centers: Vec<DVec2>,
    follow: bool,
}

impl AnimLayout {
    /// The camera of figure `i` on its frame `f`.
    fn camera(&self, i: usize, fig: &Figure, f: usize) -> Camera {
        let pixel = DVec2::new(f64::from(self.panel.0) / 2.0, f64::from(self.panel.1) / 2.0);
        let mut focus = self.centers[i];
        if self.follow {
            let probe = Camera::new(&self.view, 1.0, DVec2::ZERO, DVec2::ZERO);
            focus += probe.to_view(fig.ground_root(f));
        }
        Camera::new(&self.view, self.scale, focus, pixel)
    }
}

/// Panels fitted to figures: their size, the common scale and each figure's bound centre.
struct PanelFit {
    panel: (u32, u32),
    scale: f64,
    centers: Vec<DVec2>,
    /// How much of the panel height the tallest figure takes.
    fill: f64,
}

/// Panels for figures seen by `probe`, following the root or not.
fn fit_panels(
    figs: &[Figure],
    probe: &Camera,
    follow: bool,
    opts: &RenderOptions,
) -> Result<PanelFit> {
    let bounds: Vec<Bounds2> = figs.iter().map(|f| f.bounds(probe, follow)).collect();
    let floor = 0.1 * figs.iter().map(|f| f.height).fold(0.0, f64::max);
    let size = bounds.iter().fold(DVec2::ZERO, |s, b| s.max(b.size(floor)));
    let panel = panel_size(size, figs.len() as u32, 1, opts, DEFAULT_GIF_HEIGHT)?;
    let scale = fit_scale(size, f64::from(panel.0), f64::from(panel.1));
    let tallest = figs.iter().map(|f| f.height).fold(0.0, f64::max);
    Ok(PanelFit {
        panel,
        scale,
        centers: bounds.iter().map(Bounds2::center).collect(),
        fill: scale * tallest / f64::from(panel.1),
    })
}

fn anim_layout(figs: &[Figure], opts: &RenderOptions) -> Result<AnimLayout> {
    let view = opts.view.unwrap_or_else(|| figs[0].auto_view());
    let probe = Camera::new(&view, 1.0, DVec2::ZERO, DVec2::ZERO);
    let fixed = fit_panels(figs, &probe, false, opts)?;
    let (fit, follow) = match opts.camera {
        CameraMode::Fixed => (fixed, false),
        CameraMode::Follow => (fit_panels(figs, &probe, true, opts)?, true),
        CameraMode::Auto => {
            let tracked = fit_panels(figs, &probe, true, opts)?;
            if fixed.fill < AUTO_FOLLOW_FILL * tracked.fill {
                (tracked, true)
            } else {
                (fixed, false)
            }
        }
    };
    Ok(AnimLayout {
        view,
        panel: fit.panel,
        scale: fit.scale,
        centers: fit.centers,
        follow,
    })
}

/// The GIF frame time for clips whose first has `frame_time`: `1/fps` when given, else the
/// clip's own, times the smallest whole step that keeps the rate at most [`MAX_GIF_FPS`].
pub fn gif_frame_time(frame_time: f64, fps: Option<f64>) -> Result<f64> {
    match fps {
        Some(f) if f.is_finite() && f > 0.0 && f <= 100.0 => Ok(1.0 / f),
        Some(f) => Err(invalid(format!(
            "GIF frame rate {f} is outside (0, 100] fps"
        ))),
        None => {
            let step = (1.0 / (frame_time * MAX_GIF_FPS) - 1e-9).ceil().max(1.0);
            Ok(frame_time * step)
        }
    }
}

/// One frame of the GIF layout at time `t` seconds.
fn still(figs: &[Figure], layout: &AnimLayout, t: f64) -> Result<Pixmap> {
    let (w, h) = layout.panel;
    let cols = figs.len() as u32;
    let mut canvas =
        Pixmap::new(w * cols, h).ok_or_else(|| invalid("cannot allocate the image"))?;
    let mut panel = Pixmap::new(w, h).ok_or_else(|| invalid("cannot allocate a panel"))?;
    for (i, fig) in figs.iter().enumerate() {
        let f = fig.frame_at(t);
        let cam = &layout.camera(i, fig, f);
        let progress = if fig.frames() > 1 {
            f as f64 / (fig.frames() - 1) as f64
        } else {
            1.0
        };
        draw::draw_frame(&mut panel, fig, f, cam, progress);
        blit(&mut canvas, &panel, i as u32 * w, 0);
    }
    separators(&mut canvas, cols, 1, w, h);
    Ok(canvas)
}

/// The clips as one still image at time `t` seconds, laid out as [`render_gif`] lays them.
pub fn render_still(clips: &[&Clip], t: f64, opts: &RenderOptions) -> Result<Image> {
    let figs = figures(clips, opts)?;
    let layout = anim_layout(&figs, opts)?;
    Ok(Image {
        pixmap: still(&figs, &layout, t)?,
    })
}

/// Most frames one GIF gets: an hour at 30 fps. More means a wrong frame time (a clip whose
/// `Frame Time` reads 1e9 s) and would render for days.
pub const MAX_GIF_FRAMES: u64 = 108_000;

/// The clips as an animated, looping GIF (bytes), side by side, as long as the longest clip.
pub fn render_gif(clips: &[&Clip], opts: &RenderOptions) -> Result<Vec<u8>> {
    let figs = figures(clips, opts)?;
    let layout = anim_layout(&figs, opts)?;
    let dt = gif_frame_time(figs[0].frame_time, opts.fps)?;
    let duration = figs.iter().map(Figure::duration).fold(0.0, f64::max);
    let frames = ((duration / dt) - 1e-6).ceil().max(1.0);
    if frames > MAX_GIF_FRAMES as f64 {
        return Err(Error::Invalid {
            field: "GIF".into(),
            message: format!(
                "{duration} s at {:.3} fps would be {frames:.0} GIF frames, more than \
                 {MAX_GIF_FRAMES}; check the frame time or pass a lower --fps",
                1.0 / dt
            ),
        });
    }
    let frames = frames as u64;
    let (w, h) = layout.panel;
    let mut enc = gif_encode::GifEncoder::new(w * figs.len() as u32, h, dt)?;
    for k in 0..frames {
        let canvas = still(&figs, &layout, k as f64 * dt)?;
        enc.push(canvas.data())?;
    }
    enc.finish()
}

/// The frames shown in `n` evenly spaced cells of a clip of `frames` frames (first and last
/// included).
pub fn sheet_frames(frames: usize, n: usize) -> Vec<usize> {
    if n <= 1 || frames <= 1 {
        return vec![0; n.max(1)];
    }
    (0..n)
        .map(|i| ((i * (frames - 1)) as f64 / (n - 1) as f64).round() as usize)
        .collect()
}

/// A PNG-ready contact sheet of `n` evenly spaced frames: one clip fills a grid of cells (read
/// left to right, top to bottom); several clips get one row each. Cells follow the root.
pub fn render_sheet(clips: &[&Clip], n: usize, opts: &RenderOptions) -> Result<Image> {
    if n == 0 || n > 256 {
        return Err(invalid(format!(
            "a contact sheet of {n} frames; expected 1 to 256"
        )));
    }
    let figs = figures(clips, opts)?;
    let view = opts.view.unwrap_or_else(|| figs[0].auto_view());
    let probe = Camera::new(&view, 1.0, DVec2::ZERO, DVec2::ZERO);
    let bounds: Vec<Bounds2> = figs.iter().map(|f| f.bounds(&probe, true)).collect();
    let floor = 0.1 * figs.iter().map(|f| f.height).fold(0.0, f64::max);
    let size = bounds.iter().fold(DVec2::ZERO, |s, b| s.max(b.size(floor)));
    let (cols, rows) = if figs.len() == 1 {
        let aspect = f64::from(auto_width(size, 1000)) / 1000.0;
        // About 16:9 overall, with as few empty cells as the row count allows.
        let target = ((1.8 * n as f64 / aspect).sqrt().round() as usize).clamp(1, n);
        let rows = ((n as f64 / target as f64).round() as usize).max(1);
        let cols = n.div_ceil(rows);
        (cols, n.div_ceil(cols))
    } else {
        (n, figs.len())
    };
    let (w, h) = panel_size(size, cols as u32, rows as u32, opts, DEFAULT_CELL_HEIGHT)?;
    let scale = fit_scale(size, f64::from(w), f64::from(h));
    let pixel = DVec2::new(f64::from(w) / 2.0, f64::from(h) / 2.0);
    let mut canvas = Pixmap::new(w * cols as u32, h * rows as u32)
        .ok_or_else(|| invalid("cannot allocate the image"))?;
    canvas.fill(tiny_skia::Color::from_rgba8(
        draw::BACKGROUND[0],
        draw::BACKGROUND[1],
        draw::BACKGROUND[2],
        255,
    ));
    let mut panel = Pixmap::new(w, h).ok_or_else(|| invalid("cannot allocate a cell"))?;
    for (row, (fig, b)) in figs.iter().zip(&bounds).enumerate() {
        for (i, f) in sheet_frames(fig.frames(), n).into_iter().enumerate() {
            let (c, r) = if figs.len() == 1 {
                (i % cols, i / cols)
            } else {
                (i, row)
            };
            let focus = b.center() + probe.to_view(fig.ground_root(f));
            let cam = Camera::new(&view, scale, focus, pixel);
            let progress = if fig.frames() > 1 {
                f as f64 / (fig.frames() - 1) as f64
            } else {
                1.0
            };
            draw::draw_frame(&mut panel, fig, f, &cam, progress);
            blit(&mut canvas, &panel, c as u32 * w, r as u32 * h);
        }
    }
    separators(&mut canvas, cols as u32, rows as u32, w, h);
    Ok(Image { pixmap: canvas })
}

/// Renders the clips as a GIF file.
pub fn write_gif(path: &Path, clips: &[&Clip], opts: &RenderOptions) -> Result<()> {
    crate::atomic::write_atomic(path, &render_gif(clips, opts)?)
}

/// Renders a contact sheet of `n` frames as a PNG file.
pub fn write_sheet(path: &Path, clips: &[&Clip], n: usize, opts: &RenderOptions) -> Result<()> {
    crate::atomic::write_atomic(path, &render_sheet(clips, n, opts)?.to_png()?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::motion::Pose;
    use crate::skeleton::{Channel, Joint, Skeleton};
    use glam::{DQuat, DVec3};

    /// A 1.7 m stick person (metres, Y-up, facing +Z) that stands still for `still` frames and
    /// then walks along +X at 1.2 m/s swinging its legs; 30 fps.
    fn walker(frames: usize, still: usize, size: f64) -> Clip {
        let j = |name: &str, parent: Option<usize>, o: [f64; 3], ends: Vec<DVec3>| Joint {
            name: name.into(),
            parent,
            offset: DVec3::from(o) * size,
            channels: vec![Channel::Zrotation, Channel::Xrotation, Channel::Yrotation],
            end_sites: ends.into_iter().map(|e| e * size).collect(),
        };
        let skeleton = Skeleton::new(vec![
            j("Hips", None, [0.0, 0.95, 0.0], vec![]),
            j("Spine", Some(0), [0.0, 0.3, 0.0], vec![]),
            j("Neck", Some(1), [0.0, 0.25, 0.0], vec![]),
            j(
                "Head",
                Some(2),
                [0.0, 0.08, 0.0],
                vec![DVec3::new(0.0, 0.12, 0.0)],
            ),
            j("LeftUpLeg", Some(0), [0.1, -0.05, 0.0], vec![]),
            j("LeftLeg", Some(4), [0.0, -0.45, 0.0], vec![]),
            j(
                "LeftFoot",
                Some(5),
                [0.0, -0.42, 0.0],
                vec![DVec3::new(0.0, -0.03, 0.12)],
            ),
            j("RightUpLeg", Some(0), [-0.1, -0.05, 0.0], vec![]),
            j("RightLeg", Some(7), [0.0, -0.45, 0.0], vec![]),
            j(
                "RightFoot",
                Some(8),
                [0.0, -0.42, 0.0],
                vec![DVec3::new(0.0, -0.03, 0.12)],
            ),
            j(
                "LeftArm",
                Some(2),
                [0.18, 0.0, 0.0],
                vec![DVec3::new(0.0, -0.55, 0.0)],
            ),
            j(
                "RightArm",
                Some(2),
                [-0.18, 0.0, 0.0],
                vec![DVec3::new(0.0, -0.55, 0.0)],
            ),
        ])
        .unwrap();
        let poses = (0..frames)
            .map(|f| {
                let walking = f.saturating_sub(still) as f64 / 30.0;
                let swing = if f < still {
                    0.0
                } else {
                    0.5 * (walking * 2.0 * std::f64::consts::PI).sin()
                };
                let mut rotations = vec![DQuat::IDENTITY; skeleton.len()];
                rotations[4] = DQuat::from_rotation_x(swing);
                rotations[7] = DQuat::from_rotation_x(-swing);
                rotations[10] = DQuat::from_rotation_x(-swing);
                rotations[11] = DQuat::from_rotation_x(swing);
                let mut translations: Vec<DVec3> =
                    skeleton.joints().iter().map(|j| j.offset).collect();
                translations[0] = DVec3::new(0.0, 0.95 * size, 1.2 * walking * size);
                Pose {
                    rotations,
                    translations,
                }
            })
            .collect();
        Clip {
            skeleton,
            poses,
            frame_time: 1.0 / 30.0,
        }
    }

    fn close(a: draw::Rgb, b: draw::Rgb, tol: i32) -> bool {
        (0..3).all(|i| (i32::from(a[i]) - i32::from(b[i])).abs() <= tol)
    }

    /// Bounding box (x0, y0, x1, y1) of pixels that are none of the background colours.
    fn ink_box(img: &Image, x_range: std::ops::Range<u32>) -> (u32, u32, u32, u32) {
        let bar = (f64::from(img.height()) * 0.012).clamp(2.0, 5.0).ceil() as u32 + 1;
        let (mut x0, mut y0, mut x1, mut y1) = (u32::MAX, u32::MAX, 0, 0);
        for y in 0..img.height() - bar {
            for x in x_range.clone() {
                let p = img.pixel(x, y).unwrap();
                let paper = [draw::BACKGROUND, draw::GRID, draw::SHADOW]
                    .iter()
                    .any(|c| close(p, *c, 40));
                if !paper {
                    x0 = x0.min(x);
                    x1 = x1.max(x);
                    y0 = y0.min(y);
                    y1 = y1.max(y);
                }
            }
        }
        (x0, y0, x1, y1)
    }

    fn count(img: &Image, c: draw::Rgb) -> usize {
        let mut n = 0;
        for y in 0..img.height() {
            for x in 0..img.width() {
                n += usize::from(close(img.pixel(x, y).unwrap(), c, 10));
            }
        }
        n
    }

    #[test]
    fn a_gif_of_absurd_length_is_refused_before_rendering() {
        // Two frames 1e9 s apart shown at 30 fps would be 3e10 GIF frames.
        let mut clip = walker(2, 2, 1.0);
        clip.frame_time = 1e9;
        let opts = RenderOptions {
            fps: Some(30.0),
            height: Some(64),
            ..RenderOptions::default()
        };
        let err = render_gif(&[&clip], &opts).unwrap_err().to_string();
        assert!(err.contains("more than 108000"), "{err}");
    }

    #[test]
    fn in_place_figure_is_upright_and_fills_the_frame() {
        let clip = walker(20, 20, 1.0);
        let opts = RenderOptions {
            view: Some(View::FRONT),
            height: Some(200),
            ..RenderOptions::default()
        };
        let img = render_still(&[&clip], 0.0, &opts).unwrap();
        assert_eq!(img.height(), 200);
        let (x0, y0, x1, y1) = ink_box(&img, 0..img.width());
        let fill = f64::from(y1 - y0) / 200.0;
        println!(
            "ink box x {x0}..{x1}, y {y0}..{y1}: {:.0}% of the height",
            100.0 * fill
        );
        assert!(fill > 0.8, "the figure fills {fill} of the height");
        // The head (white circle) sits at the top, the feet at the bottom.
        let (mut sum, mut n) = (0u64, 0u64);
        for y in 0..img.height() {
            for x in 0..img.width() {
                if img.pixel(x, y) == Some(draw::HEAD) {
                    sum += u64::from(y);
                    n += 1;
                }
            }
        }
        assert!(n > 20, "no head drawn");
        let head_y = sum as f64 / n as f64;
        assert!(
            head_y < f64::from(y0) + 0.15 * f64::from(y1 - y0),
            "head at y {head_y}"
        );
        // Front view of a body facing +Z: its left (blue) is on the right of the image.
        let mean_x = |c: draw::Rgb| {
            let (mut s, mut k) = (0.0, 0.0);
            for y in 0..img.height() {
                for x in 0..img.width() {
                    if close(img.pixel(x, y).unwrap(), c, 10) {
                        s += f64::from(x);
                        k += 1.0;
                    }
                }
            }
            s / k
        };
        assert!(mean_x(draw::LEFT) > mean_x(draw::RIGHT) + 10.0);
    }

    #[test]
    fn long_walks_are_followed_so_the_figure_still_fills_the_frame() {
        // 10 s at 1.2 m/s: 12 m of travel for a 1.7 m figure.
        let clip = walker(300, 0, 1.0);
        let fill = |camera: CameraMode| {
            let opts = RenderOptions {
                height: Some(200),
                camera,
                ..RenderOptions::default()
            };
            let img = render_still(&[&clip], 5.0, &opts).unwrap();
            let (_, y0, _, y1) = ink_box(&img, 0..img.width());
            f64::from(y1 - y0) / f64::from(img.height())
        };
        let (auto, fixed) = (fill(CameraMode::Auto), fill(CameraMode::Fixed));
        println!("long walk: figure fills {auto:.2} of the height (auto), {fixed:.2} (fixed)");
        assert!(auto > 0.8, "{auto}");
        assert!(fixed < 0.6, "{fixed}");
        assert!((fill(CameraMode::Follow) - auto).abs() < 1e-9);
    }

    #[test]
    fn contacts_show_only_while_in_contact() {
        let clip = walker(40, 10, 1.0);
        let opts = RenderOptions {
            view: Some(View::SIDE),
            height: Some(160),
            contact_joints: Some(vec![6, 9]),
            ..RenderOptions::default()
        };
        let standing = render_still(&[&clip], 5.0 / 30.0, &opts).unwrap();
        let walking = render_still(&[&clip], 17.0 / 30.0, &opts).unwrap();
        let (a, b) = (
            count(&standing, draw::CONTACT),
            count(&walking, draw::CONTACT),
        );
        println!("contact pixels: standing {a}, walking {b}");
        assert!(a > 20 && b == 0, "standing {a}, walking {b}");
    }

    #[test]
    fn compare_panels_share_one_scale() {
        let small = walker(20, 20, 1.0);
        let big = walker(20, 20, 2.0);
        let opts = RenderOptions {
            view: Some(View::FRONT),
            height: Some(200),
            ..RenderOptions::default()
        };
        let same = render_still(&[&small, &small], 0.0, &opts).unwrap();
        let w = same.width() / 2;
        let left: Vec<_> = (0..w).map(|x| same.pixel(x, 100)).collect();
        let right: Vec<_> = (w..2 * w).map(|x| same.pixel(x, 100)).collect();
        assert_eq!(left[5..w as usize - 5], right[5..w as usize - 5]);
        let img = render_still(&[&small, &big], 0.0, &opts).unwrap();
        let w = img.width() / 2;
        let (_, s0, _, s1) = ink_box(&img, 3..w - 3);
        let (_, b0, _, b1) = ink_box(&img, w + 3..2 * w - 3);
        let ratio = f64::from(b1 - b0) / f64::from(s1 - s0);
        println!(
            "small {}, big {} px tall: ratio {ratio:.3}",
            s1 - s0,
            b1 - b0
        );
        assert!((ratio - 2.0).abs() < 0.12, "{ratio}");
    }

    #[test]
    fn gif_plays_at_the_clip_rate() {
        let clip = walker(45, 0, 1.0);
        let bytes = render_gif(
            &[&clip],
            &RenderOptions {
                height: Some(64),
                ..RenderOptions::default()
            },
        )
        .unwrap();
        let mut o = gif::DecodeOptions::new();
        o.set_color_output(gif::ColorOutput::Indexed);
        let mut d = o.read_info(&bytes[..]).unwrap();
        let (mut frames, mut total) = (0, 0u32);
        while let Some(f) = d.read_next_frame().unwrap() {
            frames += 1;
            total += u32::from(f.delay);
        }
        println!("{frames} GIF frames, {total} cs for 45 frames at 30 fps");
        assert_eq!(frames, 45);
        assert_eq!(total, 150);
        // 120 fps plays every third frame (40 fps), 24 fps every frame.
        assert!((gif_frame_time(1.0 / 120.0, None).unwrap() - 1.0 / 40.0).abs() < 1e-12);
        assert!((gif_frame_time(1.0 / 24.0, None).unwrap() - 1.0 / 24.0).abs() < 1e-12);
        assert!(gif_frame_time(1.0 / 30.0, Some(0.0)).is_err());
    }

    #[test]
    fn sheet_layout_and_frames() {
        assert_eq!(sheet_frames(100, 5), vec![0, 25, 50, 74, 99]);
        assert_eq!(sheet_frames(1, 3), vec![0, 0, 0]);
        let clip = walker(60, 0, 1.0);
        let opts = RenderOptions {
            height: Some(300),
            width: Some(800),
            ..RenderOptions::default()
        };
        let one = render_sheet(&[&clip], 8, &opts).unwrap();
        let two = render_sheet(&[&clip, &clip], 4, &opts).unwrap();
        println!(
            "sheet {}×{}, compare sheet {}×{}",
            one.width(),
            one.height(),
            two.width(),
            two.height()
        );
        assert!(
            one.width() <= 800 && one.width() > 780 && one.height() <= 300 && one.height() >= 290
        );
        assert_eq!(two.width(), 800);
        assert_eq!(two.height(), 300);
        assert!(render_sheet(&[&clip], 0, &opts).is_err());
        assert!(render_sheet(&[], 4, &opts).is_err());
        assert!(!one.to_png().unwrap().is_empty());
    }
}
