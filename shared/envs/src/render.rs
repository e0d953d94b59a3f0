//! 64x64 RGB pictures of states, drawn with tiny-skia, and their PNG encoding.
//!
//! The labeller shows a person two states and the goal as 64x64 images (as the original's web
//! page did), so every env renders into the same fixed-size [`Rgb64`]. The drawing helpers here
//! take world coordinates through a [`WorldView`], so other envs can reuse them.

use std::io;
use std::path::Path;

use tiny_skia::{Color, FillRule, LineCap, Paint, PathBuilder, Pixmap, Rect, Stroke, Transform};

/// Width and height of every render, in pixels.
pub const RENDER_SIZE: usize = 64;

/// Largest upscaling factor [`Rgb64::to_png_bytes`] honours (64 * 32 = 2048 pixels a side).
pub const MAX_PNG_SCALE: u32 = 32;

const BYTES: usize = RENDER_SIZE * RENDER_SIZE * 3;

/// A 64x64 RGB image, row-major from the top-left pixel, 3 bytes a pixel.
#[derive(Clone, PartialEq, Eq)]
pub struct Rgb64(pub [u8; BYTES]);

impl Default for Rgb64 {
    fn default() -> Self {
        Rgb64([0; BYTES])
    }
}

impl std::fmt::Debug for Rgb64 {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Rgb64({RENDER_SIZE}x{RENDER_SIZE})")
    }
}

impl Rgb64 {
    /// A black image.
    pub fn new() -> Self {
        Self::default()
    }

    pub fn as_bytes(&self) -> &[u8] {
        &self.0
    }

    pub fn as_bytes_mut(&mut self) -> &mut [u8] {
        &mut self.0
    }

    /// The pixel in column `x`, row `y` (row 0 at the top).
    ///
    /// # Panics
    /// When `x` or `y` is not below [`RENDER_SIZE`].
    pub fn pixel(&self, x: usize, y: usize) -> [u8; 3] {
        assert!(
            x < RENDER_SIZE && y < RENDER_SIZE,
            "pixel ({x}, {y}) outside 64x64"
        );
        let i = (y * RENDER_SIZE + x) * 3;
        [self.0[i], self.0[i + 1], self.0[i + 2]]
    }

    /// Sets the pixel in column `x`, row `y`.
    ///
    /// # Panics
    /// When `x` or `y` is not below [`RENDER_SIZE`].
    pub fn set_pixel(&mut self, x: usize, y: usize, rgb: [u8; 3]) {
        assert!(
            x < RENDER_SIZE && y < RENDER_SIZE,
            "pixel ({x}, {y}) outside 64x64"
        );
        let i = (y * RENDER_SIZE + x) * 3;
        self.0[i..i + 3].copy_from_slice(&rgb);
    }

    /// A PNG of the image upscaled `scale` times by nearest neighbour, so pixels stay crisp when
    /// shown large. `scale` is clamped to `1..=MAX_PNG_SCALE`.
    pub fn to_png_bytes(&self, scale: u32) -> Vec<u8> {
        let scale = scale.clamp(1, MAX_PNG_SCALE) as usize;
        let side = RENDER_SIZE * scale;
        let mut pixels = Vec::with_capacity(side * side * 3);
        for y in 0..side {
            let row = &self.0[(y / scale) * RENDER_SIZE * 3..][..RENDER_SIZE * 3];
            for rgb in row.chunks_exact(3) {
                for _ in 0..scale {
                    pixels.extend_from_slice(rgb);
                }
            }
        }
        let mut png_bytes = Vec::new();
        let mut encoder = png::Encoder::new(&mut png_bytes, side as u32, side as u32);
        encoder.set_color(png::ColorType::Rgb);
        encoder.set_depth(png::BitDepth::Eight);
        // Writing a well-formed RGB8 image into memory cannot fail.
        let mut writer = encoder.write_header().expect("PNG header into memory");
        writer
            .write_image_data(&pixels)
            .expect("PNG data into memory");
        writer.finish().expect("PNG end into memory");
        png_bytes
    }

    /// Writes the image as a PNG upscaled `scale` times (see [`Rgb64::to_png_bytes`]).
    pub fn write_png(&self, path: impl AsRef<Path>, scale: u32) -> io::Result<()> {
        std::fs::write(path, self.to_png_bytes(scale))
    }
}

/// Maps an axis-aligned world rectangle onto the 64x64 canvas, `+y` pointing up, keeping the
/// aspect ratio (the rectangle is centred and fills the canvas along its longer side).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WorldView {
    scale: f32,
    offset: [f32; 2],
}

impl WorldView {
    /// The view showing `[min, max]`. A degenerate rectangle gets a scale of 1 pixel per unit.
    pub fn new(min: [f32; 2], max: [f32; 2]) -> Self {
        let (w, h) = (max[0] - min[0], max[1] - min[1]);
        let side = RENDER_SIZE as f32;
        let scale = (side / w).min(side / h);
        let scale = if scale.is_finite() && scale > 0.0 {
            scale
        } else {
            1.0
        };
        let centre = [0.5 * (min[0] + max[0]), 0.5 * (min[1] + max[1])];
        WorldView {
            scale,
            offset: [
                0.5 * side - centre[0] * scale,
                0.5 * side + centre[1] * scale,
            ],
        }
    }

    /// Pixel coordinates (x right, y down; pixel centres at `.5`) of a world point.
    #[inline]
    pub fn to_pixel(&self, p: [f32; 2]) -> [f32; 2] {
        [
            self.offset[0] + p[0] * self.scale,
            self.offset[1] - p[1] * self.scale,
        ]
    }

    /// A world length in pixels.
    #[inline]
    pub fn length(&self, world: f32) -> f32 {
        world * self.scale
    }

    /// Pixels per world unit.
    pub fn scale(&self) -> f32 {
        self.scale
    }
}

/// A 64x64 canvas filled with white.
pub fn white_canvas() -> Pixmap {
    // 64x64 is a valid, non-zero size.
    let mut canvas = Pixmap::new(RENDER_SIZE as u32, RENDER_SIZE as u32).expect("64x64 pixmap");
    canvas.fill(Color::WHITE);
    canvas
}

fn paint(rgb: [u8; 3]) -> Paint<'static> {
    let mut paint = Paint::default();
    paint.set_color_rgba8(rgb[0], rgb[1], rgb[2], 255);
    paint.anti_alias = true;
    paint
}

/// Fills a disc of world `radius` at world `centre`.
pub fn fill_circle(
    canvas: &mut Pixmap,
    view: &WorldView,
    centre: [f32; 2],
    radius: f32,
    rgb: [u8; 3],
) {
    let c = view.to_pixel(centre);
    if let Some(path) = PathBuilder::from_circle(c[0], c[1], view.length(radius)) {
        canvas.fill_path(
            &path,
            &paint(rgb),
            FillRule::Winding,
            Transform::identity(),
            None,
        );
    }
}

/// Draws a capsule: the points within world `radius` of segment `a`-`b` (a thick line with
/// round caps).
pub fn draw_capsule(
    canvas: &mut Pixmap,
    view: &WorldView,
    a: [f32; 2],
    b: [f32; 2],
    radius: f32,
    rgb: [u8; 3],
) {
    draw_capsules(canvas, view, &[(a, b)], radius, rgb);
}

/// Draws several capsules of one `radius` as a single shape, so that where they overlap the
/// anti-aliased edges are not blended twice (which would show a seam).
pub fn draw_capsules(
    canvas: &mut Pixmap,
    view: &WorldView,
    segments: &[([f32; 2], [f32; 2])],
    radius: f32,
    rgb: [u8; 3],
) {
    let mut builder = PathBuilder::new();
    for &(a, b) in segments {
        let (pa, pb) = (view.to_pixel(a), view.to_pixel(b));
        builder.move_to(pa[0], pa[1]);
        // A zero-length segment would be dropped; a sliver keeps its round caps (a disc).
        let pb = if pa == pb { [pb[0] + 1e-3, pb[1]] } else { pb };
        builder.line_to(pb[0], pb[1]);
    }
    if let Some(path) = builder.finish() {
        let stroke = Stroke {
            width: view.length(2.0 * radius),
            line_cap: LineCap::Round,
            ..Stroke::default()
        };
        canvas.stroke_path(&path, &paint(rgb), &stroke, Transform::identity(), None);
    }
}

/// Fills the world rectangle `[min, max]`.
pub fn fill_rect(
    canvas: &mut Pixmap,
    view: &WorldView,
    min: [f32; 2],
    max: [f32; 2],
    rgb: [u8; 3],
) {
    let (p0, p1) = (
        view.to_pixel([min[0], max[1]]),
        view.to_pixel([max[0], min[1]]),
    );
    if let Some(rect) = Rect::from_ltrb(p0[0], p0[1], p1[0], p1[1]) {
        canvas.fill_rect(rect, &paint(rgb), Transform::identity(), None);
    }
}

/// Fills several world rectangles `(min, max)` as a single shape, so that where they touch (a
/// wall of grid cells) the anti-aliased edges are not blended twice (which would show a seam).
pub fn fill_rects(
    canvas: &mut Pixmap,
    view: &WorldView,
    rects: &[([f32; 2], [f32; 2])],
    rgb: [u8; 3],
) {
    let mut builder = PathBuilder::new();
    for &(min, max) in rects {
        let (p0, p1) = (
            view.to_pixel([min[0], max[1]]),
            view.to_pixel([max[0], min[1]]),
        );
        if let Some(rect) = Rect::from_ltrb(p0[0], p0[1], p1[0], p1[1]) {
            builder.push_rect(rect);
        }
    }
    if let Some(path) = builder.finish() {
        canvas.fill_path(
            &path,
            &paint(rgb),
            FillRule::Winding,
            Transform::identity(),
            None,
        );
    }
}

/// The closed path through world points `points` (`None` for fewer than 3).
fn polygon_path(view: &WorldView, points: &[[f32; 2]]) -> Option<tiny_skia::Path> {
    if points.len() < 3 {
        return None;
    }
    let mut builder = PathBuilder::new();
    for (i, &p) in points.iter().enumerate() {
        let q = view.to_pixel(p);
        if i == 0 {
            builder.move_to(q[0], q[1]);
        } else {
            builder.line_to(q[0], q[1]);
        }
    }
    builder.close();
    builder.finish()
}

/// Fills the polygon through world points `points` (non-zero winding; at least 3 points).
pub fn fill_polygon(canvas: &mut Pixmap, view: &WorldView, points: &[[f32; 2]], rgb: [u8; 3]) {
    if let Some(path) = polygon_path(view, points) {
        canvas.fill_path(
            &path,
            &paint(rgb),
            FillRule::Winding,
            Transform::identity(),
            None,
        );
    }
}

/// Strokes the outline of the polygon through world points `points` with a line `width_px`
/// pixels wide.
pub fn stroke_polygon(
    canvas: &mut Pixmap,
    view: &WorldView,
    points: &[[f32; 2]],
    width_px: f32,
    rgb: [u8; 3],
) {
    if let Some(path) = polygon_path(view, points) {
        let stroke = Stroke {
            width: width_px,
            ..Stroke::default()
        };
        canvas.stroke_path(&path, &paint(rgb), &stroke, Transform::identity(), None);
    }
}

/// Copies a 64x64 canvas into `out`, composited over white (alpha dropped).
///
/// # Panics
/// When the canvas is not 64x64.
pub fn canvas_to_rgb64(canvas: &Pixmap, out: &mut Rgb64) {
    assert!(
        canvas.width() as usize == RENDER_SIZE && canvas.height() as usize == RENDER_SIZE,
        "canvas is {}x{}, not 64x64",
        canvas.width(),
        canvas.height()
    );
    // tiny-skia stores premultiplied RGBA, so "over white" is colour + (255 - alpha).
    for (dst, src) in out.0.chunks_exact_mut(3).zip(canvas.data().chunks_exact(4)) {
        let white = 255 - src[3];
        dst[0] = src[0].saturating_add(white);
        dst[1] = src[1].saturating_add(white);
        dst[2] = src[2].saturating_add(white);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_world_view_maps_the_rectangle_onto_the_canvas_with_y_up() {
        let view = WorldView::new([-0.6, -0.6], [0.6, 0.6]);
        let tl = view.to_pixel([-0.6, 0.6]);
        let br = view.to_pixel([0.6, -0.6]);
        assert!(tl[0].abs() < 1e-4 && tl[1].abs() < 1e-4, "{tl:?}");
        assert!(
            (br[0] - 64.0).abs() < 1e-4 && (br[1] - 64.0).abs() < 1e-4,
            "{br:?}"
        );
        assert!((view.length(1.2) - 64.0).abs() < 1e-4);
        // A wide rectangle is centred vertically.
        let wide = WorldView::new([0.0, 0.0], [2.0, 1.0]);
        assert!((wide.to_pixel([1.0, 0.5])[1] - 32.0).abs() < 1e-4);
    }

    #[test]
    fn shapes_land_where_the_view_puts_them_over_a_white_background() {
        let view = WorldView::new([0.0, 0.0], [64.0, 64.0]);
        let mut canvas = white_canvas();
        fill_circle(&mut canvas, &view, [10.0, 54.0], 4.0, [0, 0, 255]);
        fill_rect(&mut canvas, &view, [40.0, 40.0], [50.0, 60.0], [255, 0, 0]);
        draw_capsule(
            &mut canvas,
            &view,
            [5.0, 5.0],
            [60.0, 5.0],
            2.0,
            [0, 128, 0],
        );
        let mut img = Rgb64::new();
        canvas_to_rgb64(&canvas, &mut img);
        assert_eq!(
            img.pixel(10, 10),
            [0, 0, 255],
            "disc centre (row 10 is world y = 54)"
        );
        assert_eq!(img.pixel(45, 15), [255, 0, 0], "rect");
        assert_eq!(img.pixel(30, 58), [0, 128, 0], "capsule");
        assert_eq!(img.pixel(30, 30), [255, 255, 255], "background");
    }

    #[test]
    fn touching_rectangles_filled_together_show_no_seam() {
        // Cells of 4.5 px: their shared edges fall mid-pixel.
        let view = WorldView::new([0.0, 0.0], [14.0, 14.0]);
        let cells: Vec<_> = (0..14)
            .map(|i| ([i as f32, 3.0], [i as f32 + 1.0, 4.0]))
            .collect();
        let mut canvas = white_canvas();
        fill_rects(&mut canvas, &view, &cells, [64, 64, 64]);
        let mut img = Rgb64::new();
        canvas_to_rgb64(&canvas, &mut img);
        // World y in [3, 4] is rows 45.7..50.3: rows 46..=49 are fully inside.
        for x in 0..64 {
            assert_eq!(img.pixel(x, 47), [64, 64, 64], "column {x}");
        }
        assert_eq!(img.pixel(10, 40), [255, 255, 255]);
    }

    #[test]
    fn a_png_is_upscaled_by_nearest_neighbour() {
        let mut img = Rgb64::new();
        img.set_pixel(1, 0, [200, 10, 20]);
        let bytes = img.to_png_bytes(3);
        let decoder = png::Decoder::new(bytes.as_slice());
        let mut reader = decoder.read_info().expect("valid png");
        let mut buf = vec![0; reader.output_buffer_size()];
        let info = reader.next_frame(&mut buf).expect("one frame");
        assert_eq!((info.width, info.height), (192, 192));
        let at = |x: usize, y: usize| &buf[(y * 192 + x) * 3..][..3];
        assert_eq!(at(3, 0), &[200, 10, 20]);
        assert_eq!(at(5, 2), &[200, 10, 20]);
        assert_eq!(at(6, 0), &[0, 0, 0]);
        assert_eq!(at(2, 2), &[0, 0, 0]);
        // Scale 0 is treated as 1.
        let unscaled = img.to_png_bytes(0);
        let reader = png::Decoder::new(unscaled.as_slice())
            .read_info()
            .expect("png");
        assert_eq!(reader.info().width, 64);
    }
}
