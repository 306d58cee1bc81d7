//! Pictures people would rather look at than numbers: the space-time label image (the paper's Figure 1(b)),
//! the similarity heat map with names and values in %, and PNG encoding. A tiny built-in 3×5 pixel font
//! writes the labels, so no font file or system library is needed.
//!
//! Pure functions from data to [`RgbImage`], plus [`RgbImage::write_png`]; no other I/O.

use std::io::Write;
use std::path::Path;

/// An 8-bit RGB image, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct RgbImage {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `width × height × 3` bytes.
    pub pixels: Vec<u8>,
}

/// Rigid triangles (blue, as in the paper's figures).
pub const RIGID: [u8; 3] = [44, 111, 187];
/// Deformed triangles inside a segment (red).
pub const DEFORMED: [u8; 3] = [192, 57, 43];
/// Segmented (ST = 1) but not deformed at that frame (pink).
pub const SEGMENTED: [u8; 3] = [240, 170, 160];
/// Deformed but below the noise floor (dark grey).
pub const NOISE: [u8; 3] = [90, 90, 90];
/// Segment rectangle outlines (yellow).
pub const OUTLINE: [u8; 3] = [255, 221, 0];

impl RgbImage {
    /// A `width × height` image filled with `colour`.
    pub fn new(width: usize, height: usize, colour: [u8; 3]) -> Self {
        let mut pixels = Vec::with_capacity(width * height * 3);
        for _ in 0..width * height {
            pixels.extend_from_slice(&colour);
        }
        Self { width, height, pixels }
    }

    /// Sets one pixel (ignored outside the image).
    pub fn set(&mut self, x: usize, y: usize, c: [u8; 3]) {
        if x < self.width && y < self.height {
            let i = 3 * (y * self.width + x);
            self.pixels[i..i + 3].copy_from_slice(&c);
        }
    }

    /// The colour of one pixel.
    pub fn get(&self, x: usize, y: usize) -> [u8; 3] {
        let i = 3 * (y * self.width + x);
        [self.pixels[i], self.pixels[i + 1], self.pixels[i + 2]]
    }

    /// Fills a rectangle.
    pub fn fill(&mut self, x0: usize, y0: usize, w: usize, h: usize, c: [u8; 3]) {
        for y in y0..(y0 + h).min(self.height) {
            for x in x0..(x0 + w).min(self.width) {
                self.set(x, y, c);
            }
        }
    }

    /// Outlines a rectangle (inclusive corners).
    pub fn outline(&mut self, x0: usize, y0: usize, x1: usize, y1: usize, c: [u8; 3]) {
        for x in x0..=x1 {
            self.set(x, y0, c);
            self.set(x, y1, c);
        }
        for y in y0..=y1 {
            self.set(x0, y, c);
            self.set(x1, y, c);
        }
    }

    /// Writes `text` with the built-in font at `scale` pixels per font pixel; returns the width drawn.
    pub fn text(&mut self, x: usize, y: usize, text: &str, scale: usize, c: [u8; 3]) -> usize {
        let mut cx = x;
        for ch in text.chars() {
            let g = glyph(ch);
            for (row, bits) in g.iter().enumerate() {
                for col in 0..3 {
                    if bits & (0b100 >> col) != 0 {
                        self.fill(cx + col * scale, y + row * scale, scale, scale, c);
                    }
                }
            }
            cx += 4 * scale;
        }
        cx - x
    }

    /// Encodes as PNG.
    pub fn encode_png(&self, w: impl Write) -> Result<(), png::EncodingError> {
        let mut enc = png::Encoder::new(w, self.width as u32, self.height as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut writer = enc.write_header()?;
        writer.write_image_data(&self.pixels)?;
        writer.finish()
    }

    /// Writes a PNG file.
    pub fn write_png(&self, path: &Path) -> std::io::Result<()> {
        let file = std::io::BufWriter::new(std::fs::File::create(path)?);
        self.encode_png(file).map_err(std::io::Error::other)
    }
}

/// Width in pixels of `text` at `scale`.
pub fn text_width(text: &str, scale: usize) -> usize {
    text.chars().count() * 4 * scale
}

/// 3×5 glyphs, one row per entry, bit 2 = left column. Lower case is drawn as upper case.
fn glyph(c: char) -> [u8; 5] {
    match c.to_ascii_uppercase() {
        '0' => [7, 5, 5, 5, 7],
        '1' => [2, 6, 2, 2, 7],
        '2' => [7, 1, 7, 4, 7],
        '3' => [7, 1, 7, 1, 7],
        '4' => [5, 5, 7, 1, 1],
        '5' => [7, 4, 7, 1, 7],
        '6' => [7, 4, 7, 5, 7],
        '7' => [7, 1, 1, 2, 2],
        '8' => [7, 5, 7, 5, 7],
        '9' => [7, 5, 7, 1, 7],
        'A' => [2, 5, 7, 5, 5],
        'B' => [6, 5, 6, 5, 6],
        'C' => [3, 4, 4, 4, 3],
        'D' => [6, 5, 5, 5, 6],
        'E' => [7, 4, 6, 4, 7],
        'F' => [7, 4, 6, 4, 4],
        'G' => [3, 4, 5, 5, 3],
        'H' => [5, 5, 7, 5, 5],
        'I' => [7, 2, 2, 2, 7],
        'J' => [1, 1, 1, 5, 2],
        'K' => [5, 5, 6, 5, 5],
        'L' => [4, 4, 4, 4, 7],
        'M' => [5, 7, 7, 5, 5],
        'N' => [6, 5, 5, 5, 5],
        'O' => [2, 5, 5, 5, 2],
        'P' => [6, 5, 6, 4, 4],
        'Q' => [2, 5, 5, 6, 3],
        'R' => [6, 5, 6, 5, 5],
        'S' => [3, 4, 2, 1, 6],
        'T' => [7, 2, 2, 2, 2],
        'U' => [5, 5, 5, 5, 7],
        'V' => [5, 5, 5, 5, 2],
        'W' => [5, 5, 7, 7, 5],
        'X' => [5, 5, 2, 5, 5],
        'Y' => [5, 5, 2, 2, 2],
        'Z' => [7, 1, 2, 4, 7],
        '-' => [0, 0, 7, 0, 0],
        '_' => [0, 0, 0, 0, 7],
        '.' => [0, 0, 0, 0, 2],
        ',' => [0, 0, 0, 2, 4],
        '%' => [5, 1, 2, 4, 5],
        ':' => [0, 2, 0, 2, 0],
        '/' => [1, 1, 2, 4, 4],
        '(' => [2, 4, 4, 4, 2],
        ')' => [2, 1, 1, 1, 2],
        '+' => [0, 2, 7, 2, 0],
        '=' => [0, 7, 0, 7, 0],
        '#' => [5, 7, 5, 7, 5],
        ' ' => [0; 5],
        _ => [7, 5, 5, 5, 7],
    }
}

/// One significant segment as drawn: interval and extent bounds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SegmentBox {
    /// First frame (column).
    pub first: usize,
    /// Last frame.
    pub last: usize,
    /// Smallest triangle index of the extent.
    pub min_triangle: usize,
    /// Largest triangle index of the extent.
    pub max_triangle: usize,
}

/// Per-triangle category at one frame, for the space-time image.
pub fn category(deformed: bool, segmented: bool) -> [u8; 3] {
    match (deformed, segmented) {
        (true, true) => DEFORMED,
        (true, false) => NOISE,
        (false, true) => SEGMENTED,
        (false, false) => RIGID,
    }
}

/// The space-time label image: time left to right, triangles top (index 0) to bottom, as in the paper's
/// Figure 1(b). `deformed` and `segmented` are frames × triangles. Triangles are binned into at most
/// `max_rows` rows (each pixel the mean colour of its bin); each frame is at least one pixel wide.
/// Segment rectangles (interval × extent bounds) are outlined.
pub fn space_time_image(
    deformed: &[Vec<bool>],
    segmented: &[Vec<bool>],
    boxes: &[SegmentBox],
    max_rows: usize,
) -> RgbImage {
    let frames = deformed.len();
    let n = deformed.first().map_or(0, Vec::len);
    if frames == 0 || n == 0 {
        return RgbImage::new(1, 1, RIGID);
    }
    let rows = n.min(max_rows.max(1));
    let col_w = (600 / frames).clamp(1, 12);
    let mut img = RgbImage::new(frames * col_w, rows, RIGID);
    let row_of = |t: usize| t * rows / n;
    for p in 0..frames {
        let mut acc = vec![[0u32; 4]; rows];
        for t in 0..n {
            let c = category(deformed[p][t], segmented[p][t]);
            let a = &mut acc[row_of(t)];
            a[0] += c[0] as u32;
            a[1] += c[1] as u32;
            a[2] += c[2] as u32;
            a[3] += 1;
        }
        for (r, a) in acc.iter().enumerate() {
            if let Some(red) = a[0].checked_div(a[3]) {
                let c = [red as u8, (a[1] / a[3]) as u8, (a[2] / a[3]) as u8];
                img.fill(p * col_w, r, col_w, 1, c);
            }
        }
    }
    for b in boxes {
        let (x0, x1) = (b.first * col_w, (b.last + 1) * col_w - 1);
        img.outline(x0, row_of(b.min_triangle), x1.min(img.width - 1), row_of(b.max_triangle), OUTLINE);
    }
    img
}

/// A perceptually ordered colour ramp (viridis stops), `v` in [0, 1].
pub fn ramp(v: f64) -> [u8; 3] {
    const STOPS: [[f64; 3]; 5] =
        [[68.0, 1.0, 84.0], [59.0, 82.0, 139.0], [33.0, 145.0, 140.0], [94.0, 201.0, 98.0], [253.0, 231.0, 37.0]];
    let v = if v.is_finite() { v.clamp(0.0, 1.0) } else { 0.0 };
    let x = v * (STOPS.len() - 1) as f64;
    let i = (x.floor() as usize).min(STOPS.len() - 2);
    let f = x - i as f64;
    let mut c = [0u8; 3];
    for k in 0..3 {
        c[k] = (STOPS[i][k] + f * (STOPS[i + 1][k] - STOPS[i][k])).round() as u8;
    }
    c
}

/// The similarity matrix as a heat map: row names on the left (with their index), column indices on top,
/// each cell coloured by value (0..1) and labelled in %. `groups` (optional, one per row) draws a line
/// between rows of different groups (classes).
pub fn heat_map(names: &[String], matrix: &[Vec<f64>], groups: Option<&[String]>) -> RgbImage {
    let n = names.len();
    let scale = 2;
    let cell = 30;
    let label_w = names.iter().enumerate().map(|(i, s)| text_width(&format!("{i} {s}"), scale)).max().unwrap_or(0) + 12;
    let top = 24;
    let width = label_w + n * cell + 4;
    let height = top + n * cell + 4;
    let mut img = RgbImage::new(width.max(8), height.max(8), [255, 255, 255]);
    for (i, name) in names.iter().enumerate() {
        let label = format!("{i} {name}");
        let y = top + i * cell + (cell - 5 * scale) / 2;
        img.text(label_w - 8 - text_width(&label, scale), y, &label, scale, [0, 0, 0]);
        let idx = i.to_string();
        let x = label_w + i * cell + (cell - text_width(&idx, scale)) / 2;
        img.text(x, 6, &idx, scale, [0, 0, 0]);
    }
    for i in 0..n {
        for j in 0..n {
            let v = matrix.get(i).and_then(|r| r.get(j)).copied().unwrap_or(f64::NAN);
            let c = ramp(v);
            let (x, y) = (label_w + j * cell, top + i * cell);
            img.fill(x, y, cell - 1, cell - 1, c);
            let luminance = 0.299 * c[0] as f64 + 0.587 * c[1] as f64 + 0.114 * c[2] as f64;
            let ink = if luminance > 128.0 { [0, 0, 0] } else { [255, 255, 255] };
            let txt = if v.is_finite() { format!("{:.0}", 100.0 * v) } else { "-".into() };
            img.text(x + (cell - text_width(&txt, scale)) / 2, y + (cell - 5 * scale) / 2, &txt, scale, ink);
        }
    }
    if let Some(g) = groups {
        for i in 1..n.min(g.len()) {
            if g[i] != g[i - 1] {
                let y = top + i * cell - 1;
                img.fill(label_w - 6, y, n * cell + 6, 1, [0, 0, 0]);
                let x = label_w + i * cell - 1;
                img.fill(x, top - 4, 1, n * cell + 4, [0, 0, 0]);
            }
        }
    }
    img
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn space_time_image_shows_labels_and_boxes() {
        // 4 frames × 6 triangles; triangles 2..=3 deformed in frames 1..=2 and segmented there.
        let mut d = vec![vec![false; 6]; 4];
        let mut s = vec![vec![false; 6]; 4];
        for p in 1..=2 {
            for t in 2..=3 {
                d[p][t] = true;
                s[p][t] = true;
            }
        }
        d[3][5] = true; // noise
        let b = SegmentBox { first: 1, last: 2, min_triangle: 2, max_triangle: 3 };
        let img = space_time_image(&d, &s, &[b], 100);
        let w = img.width / 4;
        assert_eq!(img.height, 6);
        assert_eq!(img.get(0, 0), RIGID);
        assert_eq!(img.get(3 * w, 5), NOISE);
        assert_eq!(img.get(w, 2), OUTLINE, "box corner");
        assert_eq!(img.get(w + w / 2, 2), OUTLINE, "box top edge");
        let mut png = Vec::new();
        img.encode_png(&mut png).unwrap();
        assert_eq!(&png[1..4], b"PNG");
    }

    #[test]
    fn heat_map_colours_follow_values() {
        let names = vec!["a".to_string(), "b".to_string()];
        let img = heat_map(&names, &[vec![1.0, 0.0], vec![0.0, 1.0]], None);
        assert!(img.width > 60 && img.height > 60);
        assert_eq!(ramp(0.0), [68, 1, 84]);
        assert_eq!(ramp(1.0), [253, 231, 37]);
    }
}
