//! Pictures people would rather look at than numbers: the space-time label image (the paper's Figure 1(b))
//! as a figure that reads on its own (title, frame and time ticks, a triangle axis, key-frame marks and a
//! legend), the similarity heat map with names, values in % and a colour scale, and PNG encoding. A tiny
//! built-in 3×5 pixel font writes the labels, so no font file or system library is needed (a plotting
//! crate would need system fonts or a bundled font file to draw any text).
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
        '[' => [6, 4, 4, 4, 6],
        ']' => [3, 1, 1, 1, 3],
        '<' => [1, 2, 4, 2, 1],
        '>' => [4, 2, 1, 2, 4],
        '|' => [2, 2, 2, 2, 2],
        '\'' => [2, 2, 0, 0, 0],
        '"' => [5, 5, 0, 0, 0],
        '!' => [2, 2, 2, 0, 2],
        '?' => [7, 1, 2, 0, 2],
        '*' => [5, 2, 7, 2, 5],
        '&' => [2, 5, 2, 5, 3],
        '×' => [0, 5, 2, 5, 0],
        'Ρ' | 'ρ' => [6, 5, 6, 4, 4],
        '→' => [2, 1, 7, 1, 2],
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

/// A rectangle of a figure, in pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Rect {
    /// Left edge.
    pub x: usize,
    /// Top edge.
    pub y: usize,
    /// Width.
    pub w: usize,
    /// Height.
    pub h: usize,
}

/// Where the parts of a space-time figure are (for tests and for anyone placing marks on it).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct FigureLayout {
    /// The title.
    pub title: Rect,
    /// The space-time image itself.
    pub plot: Rect,
    /// Key-frame marks, above the plot.
    pub key_frames: Rect,
    /// Frame and time ticks with their labels, below the plot.
    pub time_axis: Rect,
    /// Triangle ticks and labels, left of the plot.
    pub triangle_axis: Rect,
    /// The legend.
    pub legend: Rect,
}

/// What a space-time figure shows: the labels and ST mask (frames × triangles), the segment rectangles,
/// each column's frame index and time, and the columns of the key frames.
#[derive(Debug, Clone, Copy)]
pub struct SpaceTime<'a> {
    /// Title line (e.g. the sequence name).
    pub title: &'a str,
    /// Deformed labels, frames × triangles.
    pub deformed: &'a [Vec<bool>],
    /// ST mask, frames × triangles.
    pub segmented: &'a [Vec<bool>],
    /// Segment rectangles.
    pub boxes: &'a [SegmentBox],
    /// Frame index of each column.
    pub frames: &'a [u64],
    /// Time of each column, seconds.
    pub times: &'a [f64],
    /// Columns of the key frames.
    pub key_columns: &'a [usize],
}

/// Key-frame marks (dark green).
pub const KEY_FRAME: [u8; 3] = [0, 130, 70];
/// Axes, ticks and text.
pub const INK: [u8; 3] = [20, 20, 20];
/// Figure background.
pub const PAPER: [u8; 3] = [255, 255, 255];

/// A tick step from 1, 2, 5 × 10^k giving at most `max_ticks` ticks over `span`.
pub fn tick_step(span: u64, max_ticks: usize) -> u64 {
    let max_ticks = max_ticks.max(1) as u64;
    let mut step = 1u64;
    loop {
        for m in [1, 2, 5] {
            let s = step * m;
            if span / s < max_ticks {
                return s;
            }
        }
        step = step.saturating_mul(10);
        if step == u64::MAX {
            return step;
        }
    }
}

fn format_time(t: f64) -> String {
    if t.abs() >= 100.0 {
        format!("{t:.0}")
    } else if t.abs() >= 10.0 {
        format!("{t:.1}")
    } else {
        format!("{t:.2}")
    }
}

/// The space-time figure: [`space_time_image`] framed, with a title, frame numbers and times under it,
/// triangle indices left of it, key-frame marks above it and a legend below. Returns the layout too.
pub fn space_time_figure(st: &SpaceTime<'_>, max_rows: usize) -> (RgbImage, FigureLayout) {
    let scale = 2;
    let line = 5 * scale + 6;
    let plot_img = space_time_image(st.deformed, st.segmented, st.boxes, max_rows);
    let frames = st.deformed.len();
    let n = st.deformed.first().map_or(0, Vec::len);
    let tri_step = tick_step(n as u64, (plot_img.height / 40).max(2));
    let tri_labels: Vec<(usize, String)> = (0..n)
        .step_by(tri_step as usize)
        .map(|t| (if n == 0 { 0 } else { t * plot_img.height / n.max(1) }, t.to_string()))
        .collect();
    let label_w =
        tri_labels.iter().map(|(_, l)| text_width(l, scale)).max().unwrap_or(8).max(text_width("t (s)", scale));
    let left = 10 + label_w + 8;
    let title_h = 5 * 3 + 10;
    let marks_h = 12;
    let top = title_h + line + marks_h;
    let legend_items: [(&str, [u8; 3], bool); 6] = [
        ("deformed", DEFORMED, false),
        ("rigid", RIGID, false),
        ("segmented, not deformed now", SEGMENTED, false),
        ("deformed below the noise floor", NOISE, false),
        ("segment outline", OUTLINE, true),
        ("key frame", KEY_FRAME, false),
    ];
    let item_w = |label: &str| 16 + 6 + text_width(label, scale) + 18;
    let min_w = left + 16 + text_width(st.title, 3).max(360);
    let width = (left + plot_img.width + 16).max(min_w);
    // Lay the legend out in rows that fit the width.
    let mut legend_rows: Vec<Vec<usize>> = vec![Vec::new()];
    let mut x = left;
    for (i, (label, _, _)) in legend_items.iter().enumerate() {
        if x + item_w(label) > width && !legend_rows.last().expect("one row").is_empty() {
            legend_rows.push(Vec::new());
            x = left;
        }
        legend_rows.last_mut().expect("one row").push(i);
        x += item_w(label);
    }
    let axis_h = 6 + 2 * line + line;
    let legend_h = legend_rows.len() * (line + 4) + 6;
    let height = top + plot_img.height + 2 + axis_h + legend_h;
    let mut img = RgbImage::new(width, height, PAPER);
    let layout = FigureLayout {
        title: Rect { x: 0, y: 0, w: width, h: title_h },
        key_frames: Rect { x: left, y: top - marks_h, w: plot_img.width, h: marks_h },
        plot: Rect { x: left, y: top, w: plot_img.width, h: plot_img.height },
        time_axis: Rect { x: 0, y: top + plot_img.height + 1, w: width, h: axis_h },
        triangle_axis: Rect { x: 0, y: top - line - marks_h, w: left - 1, h: plot_img.height + line + marks_h },
        legend: Rect { x: 0, y: top + plot_img.height + 2 + axis_h, w: width, h: legend_h },
    };
    img.text(left, 6, st.title, 3, INK);
    // The plot and its frame.
    for y in 0..plot_img.height {
        for x in 0..plot_img.width {
            img.set(left + x, top + y, plot_img.get(x, y));
        }
    }
    img.outline(left - 1, top - 1, left + plot_img.width, top + plot_img.height, INK);
    // Triangle axis: ticks left of the frame, labels right-aligned, the axis name above.
    img.text(10, top - marks_h - line, "triangle", scale, INK);
    for (y, label) in &tri_labels {
        let y = top + y;
        img.fill(left - 6, y, 5, 1, INK);
        let ty = y.saturating_sub(2 * scale).max(top - 2);
        img.text(left - 8 - text_width(label, scale), ty, label, scale, INK);
    }
    // Frame and time axis: a tick under every column whose frame is a multiple of the step.
    let col_w = plot_img.width.checked_div(frames).unwrap_or(1);
    let span = match (st.frames.first(), st.frames.last()) {
        (Some(a), Some(b)) => b.saturating_sub(*a) + 1,
        _ => frames as u64,
    };
    let frame_step = tick_step(span, (plot_img.width / 56).max(2));
    let axis_y = top + plot_img.height + 1;
    img.text(10, axis_y + 6, "frame", scale, INK);
    img.text(10, axis_y + 6 + line, "t (s)", scale, INK);
    let mut next_free = left;
    for (col, &f) in st.frames.iter().enumerate().take(frames) {
        if f % frame_step != 0 {
            continue;
        }
        let x = left + col * col_w + col_w / 2;
        img.fill(x, axis_y, 1, 5, INK);
        let fl = f.to_string();
        let tl = st.times.get(col).map(|&t| format_time(t)).unwrap_or_default();
        let w = text_width(&fl, scale).max(text_width(&tl, scale));
        let lx = x.saturating_sub(w / 2).max(left);
        if lx < next_free {
            continue;
        }
        img.text(lx, axis_y + 6, &fl, scale, INK);
        img.text(lx, axis_y + 6 + line, &tl, scale, INK);
        next_free = lx + w + 2 * scale;
    }
    img.text(left, axis_y + 6 + 2 * line, "time →   (one column per frame)", scale, INK);
    // Key-frame marks: a small wedge above each key frame's column.
    for &c in st.key_columns {
        let x = left + c * col_w + col_w / 2;
        for (dy, half) in [(0usize, 3usize), (2, 2), (4, 1), (6, 0)] {
            img.fill(x.saturating_sub(half), top - marks_h + 2 + dy, 2 * half + 1, 2, KEY_FRAME);
        }
    }
    // The legend.
    let mut y = layout.legend.y + 4;
    for row in &legend_rows {
        let mut x = left;
        for &i in row {
            let (label, colour, outline) = legend_items[i];
            if outline {
                img.outline(x, y, x + 15, y + 5 * scale - 1, colour);
                img.outline(x + 1, y + 1, x + 14, y + 5 * scale - 2, colour);
            } else {
                img.fill(x, y, 16, 5 * scale, colour);
            }
            img.text(x + 22, y, label, scale, INK);
            x += item_w(label);
        }
        y += line + 4;
    }
    (img, layout)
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
/// each cell coloured by value (0..1) and labelled in %, and the colour scale on the right. `groups` (optional, one per row) draws a line
/// between rows of different groups (classes).
pub fn heat_map(names: &[String], matrix: &[Vec<f64>], groups: Option<&[String]>) -> RgbImage {
    let n = names.len();
    let scale = 2;
    let cell = 30;
    let label_w = names.iter().enumerate().map(|(i, s)| text_width(&format!("{i} {s}"), scale)).max().unwrap_or(0) + 12;
    let top = 24;
    // The colour scale right of the matrix: a bar from 0 % (bottom) to 100 % (top) with its labels.
    let bar_x = label_w + n * cell + 16;
    let bar_h = (n * cell).max(80);
    let width = bar_x + 16 + 6 + text_width("100%", scale) + 8;
    let height = top + bar_h + 4;
    let mut img = RgbImage::new(width.max(8), height.max(8), [255, 255, 255]);
    for y in 0..bar_h {
        let v = 1.0 - y as f64 / (bar_h - 1) as f64;
        img.fill(bar_x, top + y, 16, 1, ramp(v));
    }
    img.outline(bar_x - 1, top - 1, bar_x + 16, top + bar_h, [0, 0, 0]);
    for (v, label) in [(1.0, "100%"), (0.5, "50%"), (0.0, "0%")] {
        let y = top + ((1.0 - v) * (bar_h - 1) as f64) as usize;
        img.fill(bar_x + 16, y, 4, 1, [0, 0, 0]);
        let ty = y.saturating_sub(5 * scale / 2).clamp(top, top + bar_h - 5 * scale);
        img.text(bar_x + 16 + 6, ty, label, scale, [0, 0, 0]);
    }
    img.text(bar_x - 4, 6, "rho", scale, [0, 0, 0]);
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

    #[test]
    fn heat_map_has_a_colour_scale() {
        let names = vec!["a".to_string(), "b".to_string(), "c".to_string()];
        let m = vec![vec![1.0, 0.5, 0.0]; 3];
        let img = heat_map(&names, &m, None);
        // The bar's top is the ramp's 100 %, its bottom 0 %: find the bar by its top colour right of the cells.
        let cells_end = (0..img.width).rev().find(|&x| img.get(x, 24 + 15) == ramp(0.0)).expect("a 0 % cell");
        let bar = (cells_end + 1..img.width).find(|&x| img.get(x, 24) == ramp(1.0)).expect("the scale bar");
        let bottom = (24..img.height).rev().find(|&y| img.get(bar, y) == ramp(0.0)).expect("the bar's 0 % end");
        assert!(bottom > 24 + 60, "the bar spans the matrix");
        let ink = (bar + 16..img.width).any(|x| (24..img.height).any(|y| img.get(x, y) == [0, 0, 0]));
        assert!(ink, "the scale has labels");
    }

    type FigureInput = (Vec<Vec<bool>>, Vec<Vec<bool>>, Vec<u64>, Vec<f64>);

    fn figure_input(frames: usize, n: usize) -> FigureInput {
        let mut d = vec![vec![false; n]; frames];
        for row in d.iter_mut().take(frames / 2).skip(2) {
            for t in row.iter_mut().take(n / 2) {
                *t = true;
            }
        }
        let s = d.clone();
        let idx: Vec<u64> = (0..frames as u64).collect();
        let times: Vec<f64> = idx.iter().map(|&i| i as f64 / 30.0).collect();
        (d, s, idx, times)
    }

    fn has_ink(img: &RgbImage, r: Rect, colour: Option<[u8; 3]>) -> bool {
        (r.y..(r.y + r.h).min(img.height)).any(|y| {
            (r.x..(r.x + r.w).min(img.width)).any(|x| match colour {
                Some(c) => img.get(x, y) == c,
                None => img.get(x, y) != PAPER,
            })
        })
    }

    #[test]
    fn space_time_figure_has_title_axes_marks_and_legend() {
        let (d, s, idx, times) = figure_input(40, 300);
        let boxes = [SegmentBox { first: 2, last: 19, min_triangle: 0, max_triangle: 149 }];
        let st = SpaceTime {
            title: "bend-middle",
            deformed: &d,
            segmented: &s,
            boxes: &boxes,
            frames: &idx,
            times: &times,
            key_columns: &[0, 2, 20],
        };
        let (img, layout) = space_time_figure(&st, 1200);
        let plain = space_time_image(&d, &s, &boxes, 1200);
        assert_eq!((layout.plot.w, layout.plot.h), (plain.width, plain.height));
        assert_eq!(img.get(layout.plot.x, layout.plot.y), plain.get(0, 0), "the plot is the plain image");
        assert!(img.width >= layout.plot.x + layout.plot.w + 16 && img.height > layout.plot.h + 80);
        assert_eq!(img.height, layout.legend.y + layout.legend.h, "the legend closes the figure");
        for (what, r) in [
            ("title", layout.title),
            ("time axis", layout.time_axis),
            ("triangle axis", layout.triangle_axis),
            ("legend", layout.legend),
        ] {
            assert!(has_ink(&img, r, Some(INK)), "{what} has text");
        }
        for c in [DEFORMED, RIGID, SEGMENTED, NOISE, OUTLINE, KEY_FRAME] {
            assert!(has_ink(&img, layout.legend, Some(c)), "legend swatch {c:?}");
        }
        assert!(has_ink(&img, layout.key_frames, Some(KEY_FRAME)), "key-frame marks");
        let mark_x = layout.plot.x + 20 * (layout.plot.w / 40) + layout.plot.w / 80;
        let column = Rect { x: mark_x, y: layout.key_frames.y, w: 1, h: layout.key_frames.h };
        assert!(has_ink(&img, column, Some(KEY_FRAME)), "a mark above key frame 20");
        assert_eq!(img.get(layout.plot.x - 1, layout.plot.y + 5), INK, "the plot is framed");
    }

    #[test]
    fn tick_steps_are_round_and_few() {
        assert_eq!(tick_step(10, 10), 2);
        assert_eq!(tick_step(9, 10), 1);
        assert_eq!(tick_step(1000, 10), 200);
        assert_eq!(tick_step(0, 3), 1);
        for span in [1u64, 7, 99, 1234, 50_000] {
            let step = tick_step(span, 8);
            assert!(span / step < 8, "{span}: {step}");
        }
    }
}
