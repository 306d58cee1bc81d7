//! Stanford PLY: the reader ([`parse_ply`]) for ascii, binary little-endian and binary big-endian files,
//! and the writer ([`write_ply`]) with optional per-face colours.
//!
//! Read: the `vertex` element's `x`, `y`, `z` (any numeric type, usually float or double) and the `face`
//! element's `vertex_indices` (or `vertex_index`) list with any integer count and item types; polygons are
//! fan-triangulated like OBJ faces. Other properties and elements are skipped. Ascii bodies carry one
//! element instance per line (blank lines are skipped), as every PLY writer does.

use std::io::Write;

use super::scan::{Cursor, parse_int, show};
use super::{MeshData, ReadError};
use crate::math::Vec3;

/// How a PLY body is encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlyFormat {
    /// Text.
    Ascii,
    /// Binary, little-endian.
    BinaryLittleEndian,
    /// Binary, big-endian.
    BinaryBigEndian,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn parse(name: &[u8]) -> Option<Scalar> {
        Some(match name {
            b"char" | b"int8" => Scalar::I8,
            b"uchar" | b"uint8" => Scalar::U8,
            b"short" | b"int16" => Scalar::I16,
            b"ushort" | b"uint16" => Scalar::U16,
            b"int" | b"int32" => Scalar::I32,
            b"uint" | b"uint32" => Scalar::U32,
            b"float" | b"float32" => Scalar::F32,
            b"double" | b"float64" => Scalar::F64,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }

    fn is_integer(self) -> bool {
        !matches!(self, Scalar::F32 | Scalar::F64)
    }

    /// Decodes one value from exactly `self.size()` bytes.
    #[inline(always)]
    fn decode(self, b: &[u8], big: bool) -> f64 {
        macro_rules! get {
            ($t:ty, $n:expr) => {{
                let mut a = [0u8; $n];
                a.copy_from_slice(&b[..$n]);
                if big { <$t>::from_be_bytes(a) } else { <$t>::from_le_bytes(a) }
            }};
        }
        match self {
            Scalar::I8 => f64::from(b[0] as i8),
            Scalar::U8 => f64::from(b[0]),
            Scalar::I16 => f64::from(get!(i16, 2)),
            Scalar::U16 => f64::from(get!(u16, 2)),
            Scalar::I32 => f64::from(get!(i32, 4)),
            Scalar::U32 => f64::from(get!(u32, 4)),
            Scalar::F32 => f64::from(get!(f32, 4)),
            Scalar::F64 => get!(f64, 8),
        }
    }

    /// Decodes one integer (only for integer types).
    #[inline(always)]
    fn decode_int(self, b: &[u8], big: bool) -> i64 {
        self.decode(b, big) as i64
    }
}

#[derive(Debug, Clone)]
enum Property {
    Scalar(Scalar),
    List { count: Scalar, item: Scalar },
}

#[derive(Debug, Clone)]
struct Element {
    name: Vec<u8>,
    count: u64,
    properties: Vec<(Vec<u8>, Property)>,
    /// Header line of the `element` statement, for messages.
    line: usize,
}

/// What the reader wants from the vertex and face elements.
struct Wanted {
    xyz: [usize; 3],
    face_list: Option<usize>,
}

/// Parses a PLY file from `bytes`; `origin` names the source in errors.
///
/// Header errors name the header line; ascii body errors name the line; binary body errors name the
/// byte offset. Checked: the magic and format line, property types, a vertex element with scalar `x`,
/// `y`, `z`, value counts per line (ascii), truncation, non-finite coordinates, face lists with fewer than
/// three vertices, negative, non-integer or out-of-range indices.
pub fn parse_ply(bytes: &[u8], origin: &str) -> Result<MeshData, ReadError> {
    let lerr = |line: usize, reason: String| ReadError::Line { origin: origin.to_string(), line, reason };
    let (format, elements, body_start, body_line) = parse_header(bytes, origin)?;
    let Some(vertex_el) = elements.iter().position(|e| e.name == b"vertex") else {
        return Err(lerr(1, "the header declares no `element vertex`".into()));
    };
    let vertex_count = elements[vertex_el].count;
    let mut xyz = [usize::MAX; 3];
    for (axis, name) in [b"x", b"y", b"z"].iter().enumerate() {
        let el = &elements[vertex_el];
        match el.properties.iter().position(|(n, _)| n == name) {
            Some(i) if matches!(el.properties[i].1, Property::Scalar(_)) => xyz[axis] = i,
            _ => {
                return Err(lerr(el.line, format!("element vertex has no scalar property {}", show(*name))));
            }
        }
    }
    let face_el = elements.iter().position(|e| e.name == b"face");
    let mut face_list = None;
    if let Some(f) = face_el {
        let el = &elements[f];
        let found = el
            .properties
            .iter()
            .position(|(n, p)| (n == b"vertex_indices" || n == b"vertex_index") && matches!(p, Property::List { .. }));
        match found {
            Some(i) => {
                if let Property::List { count, item } = el.properties[i].1
                    && (!count.is_integer() || !item.is_integer())
                {
                    return Err(lerr(el.line, "face vertex_indices must be a list of integers".into()));
                }
                face_list = Some(i);
            }
            None => return Err(lerr(el.line, "element face has no list property vertex_indices".into())),
        }
    }
    let wanted = Wanted { xyz, face_list };
    // Capacity bounded by the file size, never by a count the file claims.
    let body = &bytes[body_start..];
    let mut mesh = MeshData {
        positions: Vec::with_capacity((vertex_count as usize).min(body.len() / 2)),
        faces: Vec::with_capacity(face_el.map_or(0, |f| (elements[f].count as usize).min(body.len() / 4))),
    };
    let ctx = Ctx { origin, vertex_count, wanted: &wanted, vertex_el, face_el };
    match format {
        PlyFormat::Ascii => read_ascii(body, body_line, &elements, &ctx, &mut mesh)?,
        PlyFormat::BinaryLittleEndian => read_binary(body, body_start, false, &elements, &ctx, &mut mesh)?,
        PlyFormat::BinaryBigEndian => read_binary(body, body_start, true, &elements, &ctx, &mut mesh)?,
    }
    if mesh.positions.is_empty() {
        return Err(ReadError::Content { origin: origin.to_string(), reason: "no vertices".into() });
    }
    Ok(mesh)
}

struct Ctx<'a> {
    origin: &'a str,
    vertex_count: u64,
    wanted: &'a Wanted,
    vertex_el: usize,
    face_el: Option<usize>,
}

type Header = (PlyFormat, Vec<Element>, usize, usize);

fn parse_header(bytes: &[u8], origin: &str) -> Result<Header, ReadError> {
    let lerr = |line: usize, reason: String| ReadError::Line { origin: origin.to_string(), line, reason };
    let mut c = Cursor::new(bytes, 1);
    if c.token() != b"ply" || !c.at_eol() {
        let bom = if bytes.starts_with(b"\xEF\xBB\xBF") { " (remove the UTF-8 byte-order mark before it)" } else { "" };
        return Err(lerr(1, format!("not a PLY file: the first line must be `ply`{bom}")));
    }
    c.next_line();
    let mut format = None;
    let mut elements: Vec<Element> = Vec::new();
    loop {
        if c.at_end() {
            return Err(lerr(c.line(), "the header has no `end_header` line (file truncated?)".into()));
        }
        let line = c.line();
        let keyword = c.token();
        match keyword {
            b"format" => {
                let f = match c.token() {
                    b"ascii" => PlyFormat::Ascii,
                    b"binary_little_endian" => PlyFormat::BinaryLittleEndian,
                    b"binary_big_endian" => PlyFormat::BinaryBigEndian,
                    other => {
                        return Err(lerr(
                            line,
                            format!(
                                "unknown format {:?}; expected ascii, binary_little_endian or binary_big_endian",
                                show(other)
                            ),
                        ));
                    }
                };
                if c.token() != b"1.0" {
                    return Err(lerr(line, "unsupported PLY version; only 1.0 exists".into()));
                }
                format = Some(f);
            }
            b"comment" | b"obj_info" | b"" => {}
            b"element" => {
                let name = c.token().to_vec();
                let count_tok = c.token();
                let count = parse_int(count_tok).filter(|&n| n >= 0).ok_or_else(|| {
                    lerr(line, format!("element count {:?} is not a non-negative integer", show(count_tok)))
                })?;
                if name.is_empty() {
                    return Err(lerr(line, "element without a name".into()));
                }
                elements.push(Element { name, count: count as u64, properties: Vec::new(), line });
            }
            b"property" => {
                let Some(el) = elements.last_mut() else {
                    return Err(lerr(line, "property before any element".into()));
                };
                let t = c.token();
                let scalar = |tok: &[u8]| {
                    Scalar::parse(tok).ok_or_else(|| {
                        lerr(
                            line,
                            format!("unknown property type {:?}; expected char, uchar, short, ushort, int, uint, float or double (or int8 ... float64)", show(tok)),
                        )
                    })
                };
                let prop = if t == b"list" {
                    let count = scalar(c.token())?;
                    let item = scalar(c.token())?;
                    if !count.is_integer() {
                        return Err(lerr(line, "a list count type must be an integer type".into()));
                    }
                    Property::List { count, item }
                } else {
                    Property::Scalar(scalar(t)?)
                };
                let name = c.token();
                if name.is_empty() {
                    return Err(lerr(line, "property without a name".into()));
                }
                el.properties.push((name.to_vec(), prop));
            }
            b"end_header" => {
                c.next_line();
                let Some(format) = format else {
                    return Err(lerr(line, "the header has no `format` line".into()));
                };
                let body_start = bytes.len() - remaining(&c, bytes);
                return Ok((format, elements, body_start, c.line()));
            }
            other => return Err(lerr(line, format!("unknown header keyword {:?}", show(other)))),
        }
        c.next_line();
    }
}

/// How many bytes the cursor has not consumed (the cursor keeps its position private).
fn remaining(c: &Cursor<'_>, bytes: &[u8]) -> usize {
    c.remaining_len().min(bytes.len())
}

fn face_index(raw: i64, vertex_count: u64) -> Result<u32, String> {
    if raw < 0 {
        return Err(format!("face vertex index {raw} is negative"));
    }
    if raw as u64 >= vertex_count {
        return Err(format!("face vertex index {raw} is out of range: the file has {vertex_count} vertices (0-based)"));
    }
    u32::try_from(raw).map_err(|_| format!("face vertex index {raw} is too large for u32 indices"))
}

fn push_polygon(polygon: &[u32], faces: &mut Vec<[u32; 3]>) -> Result<(), String> {
    if polygon.len() < 3 {
        return Err(format!("face has {} vertices; a face needs at least 3", polygon.len()));
    }
    let first = polygon[0];
    for pair in polygon[1..].windows(2) {
        faces.push([first, pair[0], pair[1]]);
    }
    Ok(())
}

fn read_ascii(
    body: &[u8],
    first_line: usize,
    elements: &[Element],
    ctx: &Ctx<'_>,
    mesh: &mut MeshData,
) -> Result<(), ReadError> {
    let lerr = |line: usize, reason: String| ReadError::Line { origin: ctx.origin.to_string(), line, reason };
    let mut c = Cursor::new(body, first_line);
    let mut polygon = Vec::with_capacity(8);
    for (ei, el) in elements.iter().enumerate() {
        let name = String::from_utf8_lossy(&el.name).into_owned();
        for k in 0..el.count {
            while !c.at_end() && c.at_eol() {
                c.next_line();
            }
            let line = c.line();
            if c.at_end() {
                return Err(lerr(line, format!("file ends after {k} of {} {name} elements (truncated?)", el.count)));
            }
            let mut p = [0.0; 3];
            polygon.clear();
            for (pi, (pname, prop)) in el.properties.iter().enumerate() {
                match prop {
                    Property::Scalar(t) => {
                        let tok = c.token();
                        if tok.is_empty() {
                            return Err(lerr(line, format!("{name} {k}: missing value for property {}", show(pname))));
                        }
                        if ei == ctx.vertex_el
                            && let Some(axis) = ctx.wanted.xyz.iter().position(|&a| a == pi)
                        {
                            // A `float` property holds the f32 nearest to the text, as a binary file would.
                            let parsed = if *t == Scalar::F32 {
                                fast_float2::parse::<f32, _>(tok).map(f64::from)
                            } else {
                                fast_float2::parse::<f64, _>(tok)
                            };
                            let x = parsed.map_err(|_| {
                                lerr(line, format!("vertex {k}: {} value {:?} is not a number", show(pname), show(tok)))
                            })?;
                            if !x.is_finite() {
                                return Err(lerr(
                                    line,
                                    format!("vertex {k}: {} value {:?} is not finite", show(pname), show(tok)),
                                ));
                            }
                            p[axis] = x;
                        } else {
                            let ok = if t.is_integer() {
                                parse_int(tok).is_some()
                            } else {
                                fast_float2::parse::<f64, _>(tok).is_ok()
                            };
                            if !ok {
                                return Err(lerr(
                                    line,
                                    format!(
                                        "{name} {k}: {} value {:?} is not a number of its type",
                                        show(pname),
                                        show(tok)
                                    ),
                                ));
                            }
                        }
                    }
                    Property::List { .. } => {
                        let tok = c.token();
                        let n = parse_int(tok).filter(|&n| n >= 0).ok_or_else(|| {
                            lerr(line, format!("{name} {k}: list length {:?} is not a non-negative integer", show(tok)))
                        })?;
                        let is_faces = Some(ei) == ctx.face_el && ctx.wanted.face_list == Some(pi);
                        for _ in 0..n {
                            let tok = c.token();
                            if tok.is_empty() {
                                return Err(lerr(
                                    line,
                                    format!("{name} {k}: the list says {n} values but the line ends early"),
                                ));
                            }
                            let v = parse_int(tok);
                            if is_faces {
                                let v = v.ok_or_else(|| {
                                    lerr(line, format!("face {k}: vertex index {:?} is not an integer", show(tok)))
                                })?;
                                polygon.push(
                                    face_index(v, ctx.vertex_count)
                                        .map_err(|r| lerr(line, format!("face {k}: {r}")))?,
                                );
                            } else if v.is_none() && fast_float2::parse::<f64, _>(tok).is_err() {
                                return Err(lerr(
                                    line,
                                    format!("{name} {k}: list value {:?} is not a number", show(tok)),
                                ));
                            }
                        }
                        if is_faces {
                            push_polygon(&polygon, &mut mesh.faces)
                                .map_err(|r| lerr(line, format!("face {k}: {r}")))?;
                        }
                    }
                }
            }
            if !c.at_eol() {
                return Err(lerr(line, format!("{name} {k}: more values than the header's properties declare")));
            }
            if ei == ctx.vertex_el {
                mesh.positions.push(p);
            }
            c.next_line();
        }
    }
    Ok(())
}

fn read_binary(
    body: &[u8],
    body_start: usize,
    big: bool,
    elements: &[Element],
    ctx: &Ctx<'_>,
    mesh: &mut MeshData,
) -> Result<(), ReadError> {
    let berr = |at: usize, reason: String| ReadError::Byte {
        origin: ctx.origin.to_string(),
        offset: (body_start + at) as u64,
        reason,
    };
    let mut pos = 0usize;
    let mut polygon = Vec::with_capacity(8);
    for (ei, el) in elements.iter().enumerate() {
        let name = String::from_utf8_lossy(&el.name).into_owned();
        let truncated = |at: usize, k: u64| berr(at, format!("file ends in {name} {k} of {} (truncated?)", el.count));
        // Fast path: a vertex element of scalars only has a fixed record size.
        let fixed: Option<usize> = el
            .properties
            .iter()
            .map(|(_, p)| match p {
                Property::Scalar(t) => Some(t.size()),
                Property::List { .. } => None,
            })
            .sum();
        if fixed == Some(0) {
            // Records without properties hold no bytes, however many the header declares.
            continue;
        }
        for k in 0..el.count {
            if let Some(size) = fixed
                && body.len() - pos < size
            {
                return Err(truncated(pos, k));
            }
            let record = pos;
            let mut p = [0.0; 3];
            polygon.clear();
            for (pi, (_, prop)) in el.properties.iter().enumerate() {
                match *prop {
                    Property::Scalar(t) => {
                        let s = t.size();
                        let Some(b) = body.get(pos..pos + s) else { return Err(truncated(pos, k)) };
                        if ei == ctx.vertex_el
                            && let Some(axis) = ctx.wanted.xyz.iter().position(|&a| a == pi)
                        {
                            let x = t.decode(b, big);
                            if !x.is_finite() {
                                return Err(berr(
                                    pos,
                                    format!("vertex {k}: coordinate {} is not finite", ["x", "y", "z"][axis]),
                                ));
                            }
                            p[axis] = x;
                        }
                        pos += s;
                    }
                    Property::List { count, item } => {
                        let cs = count.size();
                        let Some(b) = body.get(pos..pos + cs) else { return Err(truncated(pos, k)) };
                        let n = count.decode_int(b, big);
                        if n < 0 {
                            return Err(berr(pos, format!("{name} {k}: negative list length {n}")));
                        }
                        pos += cs;
                        let is = item.size();
                        let len = (n as usize).checked_mul(is).filter(|&l| l <= body.len() - pos);
                        let Some(len) = len else { return Err(truncated(pos, k)) };
                        if Some(ei) == ctx.face_el && ctx.wanted.face_list == Some(pi) {
                            for j in 0..n as usize {
                                let at = pos + j * is;
                                let v = item.decode_int(&body[at..at + is], big);
                                polygon.push(
                                    face_index(v, ctx.vertex_count).map_err(|r| berr(at, format!("face {k}: {r}")))?,
                                );
                            }
                            push_polygon(&polygon, &mut mesh.faces)
                                .map_err(|r| berr(record, format!("face {k}: {r}")))?;
                        }
                        pos += len;
                    }
                }
            }
            if ei == ctx.vertex_el {
                mesh.positions.push(p);
            }
        }
    }
    Ok(())
}

/// Writes a PLY file: `double` x, y, z per vertex; faces as a `uchar`-counted `int` (or `uint` when
/// indices exceed `i32`) list, plus `uchar` `red`, `green`, `blue` per face when `face_colours` is given
/// (it must have one colour per face).
pub fn write_ply(
    w: &mut impl Write,
    positions: &[Vec3],
    faces: &[[u32; 3]],
    face_colours: Option<&[[u8; 3]]>,
    format: PlyFormat,
) -> std::io::Result<()> {
    if let Some(c) = face_colours
        && c.len() != faces.len()
    {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!("write_ply: {} face colours for {} faces", c.len(), faces.len()),
        ));
    }
    let mut w = std::io::BufWriter::new(w);
    let wide = faces.iter().flatten().any(|&v| v > i32::MAX as u32);
    let format_name = match format {
        PlyFormat::Ascii => "ascii",
        PlyFormat::BinaryLittleEndian => "binary_little_endian",
        PlyFormat::BinaryBigEndian => "binary_big_endian",
    };
    writeln!(w, "ply\nformat {format_name} 1.0\ncomment written by strainmatch")?;
    writeln!(w, "element vertex {}\nproperty double x\nproperty double y\nproperty double z", positions.len())?;
    writeln!(
        w,
        "element face {}\nproperty list uchar {} vertex_indices",
        faces.len(),
        if wide { "uint" } else { "int" }
    )?;
    if face_colours.is_some() {
        writeln!(w, "property uchar red\nproperty uchar green\nproperty uchar blue")?;
    }
    writeln!(w, "end_header")?;
    let big = format == PlyFormat::BinaryBigEndian;
    let f64_bytes = |x: f64| if big { x.to_be_bytes() } else { x.to_le_bytes() };
    let u32_bytes = |x: u32| if big { x.to_be_bytes() } else { x.to_le_bytes() };
    match format {
        PlyFormat::Ascii => {
            for p in positions {
                writeln!(w, "{:?} {:?} {:?}", p[0], p[1], p[2])?;
            }
            for (i, f) in faces.iter().enumerate() {
                write!(w, "3 {} {} {}", f[0], f[1], f[2])?;
                if let Some(c) = face_colours {
                    write!(w, " {} {} {}", c[i][0], c[i][1], c[i][2])?;
                }
                writeln!(w)?;
            }
        }
        PlyFormat::BinaryLittleEndian | PlyFormat::BinaryBigEndian => {
            for p in positions {
                for &x in p {
                    w.write_all(&f64_bytes(x))?;
                }
            }
            for (i, f) in faces.iter().enumerate() {
                w.write_all(&[3])?;
                for &v in f {
                    w.write_all(&u32_bytes(v))?;
                }
                if let Some(c) = face_colours {
                    w.write_all(&c[i])?;
                }
            }
        }
    }
    w.flush()
}
