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
//! camera is fixed and fitted to the bounding box of the whole motion; a contact sheet's cells
//! follow the root over the ground at one common scale, so the figure fills every cell and the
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
        self.pixmap.pixel(x, y).map(|p| [p.red(), p.green(), p.blue()])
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
            if c.poses.iter().any(|p| p.rotations.len() != n || p.translations.len() != n) {
                return Err(invalid(format!("clip {i} does not have one transform per joint")));
            }
            if c.poses.iter().any(|p| !p.translations.iter().all(|t| t.is_finite()) || !p.rotations.iter().all(|q| q.is_finite())) {
                return Err(invalid(format!("clip {i} has non-finite transforms")));
            }
            Ok(Figure::new(c, opts.contact_joints.as_deref(), opts.contact_speed_mps))
        })
        .collect()
}

fn check_side(name: &str, v: u32) -> Result<u32> {
    if !(16..=MAX_SIDE).contains(&v) {
        return Err(invalid(format!("{name} {v} px is outside 16 to {MAX_SIDE}")));
    }
    Ok(v)
}

/// Panel size for `cols × rows` panels showing view bounds of `size`, from the options.
fn panel_size(size: DVec2, cols: u32, rows: u32, opts: &RenderOptions, default_h: u32) -> Result<(u32, u32)> {
    let aspect = f64::from(auto_width(size, 1000)) / 1000.0;
    let (w, h) = match (opts.width, opts.height) {
        (Some(w), Some(h)) => (check_side("width", w)? / cols, check_side("height", h)? / rows),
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
        return Err(invalid(format!("panels of {w}×{h} px are too small to draw in")));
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

/// The fixed cameras of an animation: one panel per figure, fitted to every figure's whole
/// motion at one common scale.
struct StaticLayout {
    panel: (u32, u32),
    cameras: Vec<Camera>,
}

fn static_layout(figs: &[Figure], opts: &RenderOptions) -> Result<StaticLayout> {
    let view = opts.view.unwrap_or_else(|| figs[0].auto_view());
    let probe = Camera::new(&view, 1.0, DVec2::ZERO, DVec2::ZERO);
    let bounds: Vec<Bounds2> = figs.iter().map(|f| f.bounds(&probe, false)).collect();
    let floor = 0.1 * figs.iter().map(|f| f.height).fold(0.0, f64::max);
    let size = bounds.iter().fold(DVec2::ZERO, |s, b| s.max(b.size(floor)));
    let cols = figs.len() as u32;
    let panel = panel_size(size, cols, 1, opts, DEFAULT_GIF_HEIGHT)?;
    let scale = fit_scale(size, f64::from(panel.0), f64::from(panel.1));
    let pixel = DVec2::new(f64::from(panel.0) / 2.0, f64::from(panel.1) / 2.0);
    let cameras = bounds
        .iter()
        .map(|b| Camera::new(&view, scale, b.center(), pixel))
        .collect();
    Ok(StaticLayout { panel, cameras })
}

/// The GIF frame time for clips whose first has `frame_time`: `1/fps` when given, else the
/// clip's own, times the smallest whole step that keeps the rate at most [`MAX_GIF_FPS`].
pub fn gif_frame_time(frame_time: f64, fps: Option<f64>) -> Result<f64> {
    match fps {
        Some(f) if f.is_finite() && f > 0.0 && f <= 100.0 => Ok(1.0 / f),
        Some(f) => Err(invalid(format!("GIF frame rate {f} is outside (0, 100] fps"))),
        None => {
            let step = (1.0 / (frame_time * MAX_GIF_FPS) - 1e-9).ceil().max(1.0);
            Ok(frame_time * step)
        }
    }
}

/// One frame of the GIF layout at time `t` seconds.
fn still(figs: &[Figure], layout: &StaticLayout, t: f64) -> Result<Pixmap> {
    let (w, h) = layout.panel;
    let cols = figs.len() as u32;
    let mut canvas = Pixmap::new(w * cols, h).ok_or_else(|| invalid("cannot allocate the image"))?;
    let mut panel = Pixmap::new(w, h).ok_or_else(|| invalid("cannot allocate a panel"))?;
    for (i, (fig, cam)) in figs.iter().zip(&layout.cameras).enumerate() {
        let f = fig.frame_at(t);
        let progress = if fig.frames() > 1 { f as f64 / (fig.frames() - 1) as f64 } else { 1.0 };
        draw::draw_frame(&mut panel, fig, f, cam, progress);
        blit(&mut canvas, &panel, i as u32 * w, 0);
    }
    separators(&mut canvas, cols, 1, w, h);
    Ok(canvas)
}

/// The clips as one still image at time `t` seconds, laid out as [`render_gif`] lays them.
pub fn render_still(clips: &[&Clip], t: f64, opts: &RenderOptions) -> Result<Image> {
    let figs = figures(clips, opts)?;
    let layout = static_layout(&figs, opts)?;
    Ok(Image {
        pixmap: still(&figs, &layout, t)?,
    })
}

/// The clips as an animated, looping GIF (bytes), side by side, as long as the longest clip.
pub fn render_gif(clips: &[&Clip], opts: &RenderOptions) -> Result<Vec<u8>> {
    let figs = figures(clips, opts)?;
    let layout = static_layout(&figs, opts)?;
    let dt = gif_frame_time(figs[0].frame_time, opts.fps)?;
    let duration = figs.iter().map(Figure::duration).fold(0.0, f64::max);
    let frames = ((duration / dt) - 1e-6).ceil().max(1.0) as u64;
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
        return Err(invalid(format!("a contact sheet of {n} frames; expected 1 to 256")));
    }
    let figs = figures(clips, opts)?;
    let view = opts.view.unwrap_or_else(|| figs[0].auto_view());
    let probe = Camera::new(&view, 1.0, DVec2::ZERO, DVec2::ZERO);
    let bounds: Vec<Bounds2> = figs.iter().map(|f| f.bounds(&probe, true)).collect();
    let floor = 0.1 * figs.iter().map(|f| f.height).fold(0.0, f64::max);
    let size = bounds.iter().fold(DVec2::ZERO, |s, b| s.max(b.size(floor)));
    let (cols, rows) = if figs.len() == 1 {
        let aspect = f64::from(auto_width(size, 1000)) / 1000.0;
        // About 16:9 overall.
        let cols = ((1.8 * n as f64 / aspect).sqrt().round() as usize).clamp(1, n);
        (cols, n.div_ceil(cols))
    } else {
        (n, figs.len())
    };
    let (w, h) = panel_size(size, cols as u32, rows as u32, opts, DEFAULT_CELL_HEIGHT)?;
    let scale = fit_scale(size, f64::from(w), f64::from(h));
    let pixel = DVec2::new(f64::from(w) / 2.0, f64::from(h) / 2.0);
    let mut canvas =
        Pixmap::new(w * cols as u32, h * rows as u32).ok_or_else(|| invalid("cannot allocate the image"))?;
    canvas.fill(tiny_skia::Color::from_rgba8(draw::BACKGROUND[0], draw::BACKGROUND[1], draw::BACKGROUND[2], 255));
    let mut panel = Pixmap::new(w, h).ok_or_else(|| invalid("cannot allocate a cell"))?;
    for (row, (fig, b)) in figs.iter().zip(&bounds).enumerate() {
        for (i, f) in sheet_frames(fig.frames(), n).into_iter().enumerate() {
            let (c, r) = if figs.len() == 1 { (i % cols, i / cols) } else { (i, row) };
            let focus = b.center() + probe.to_view(fig.ground_root(f));
            let cam = Camera::new(&view, scale, focus, pixel);
            let progress = if fig.frames() > 1 { f as f64 / (fig.frames() - 1) as f64 } else { 1.0 };
            draw::draw_frame(&mut panel, fig, f, &cam, progress);
            blit(&mut canvas, &panel, c as u32 * w, r as u32 * h);
        }
    }
    separators(&mut canvas, cols as u32, rows as u32, w, h);
    Ok(Image { pixmap: canvas })
}

/// Writes bytes atomically (`<path>.tmp`, then rename).
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let io = |source| Error::Io {
        path: path.to_path_buf(),
        source,
    };
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    std::fs::write(&tmp, bytes).map_err(io)?;
    std::fs::rename(&tmp, path).map_err(io)
}

/// Renders the clips as a GIF file.
pub fn write_gif(path: &Path, clips: &[&Clip], opts: &RenderOptions) -> Result<()> {
    write_atomic(path, &render_gif(clips, opts)?)
}

/// Renders a contact sheet of `n` frames as a PNG file.
pub fn write_sheet(path: &Path, clips: &[&Clip], n: usize, opts: &RenderOptions) -> Result<()> {
    write_atomic(path, &render_sheet(clips, n, opts)?.to_png()?)
}
