//! Wavefront OBJ: the reader ([`parse_obj`]) and writer ([`write_obj`]) of the geometry strainmatch uses.
//!
//! Read: `v x y z [w | r g b]` (extra values ignored) and `f` lines in the `v`, `v/vt`, `v//vn` and
//! `v/vt/vn` forms with positive (1-based) or negative (relative) indices. A polygon `a b c d ...` is
//! fan-triangulated as `(a,b,c), (a,c,d), ...` in file order, so every frame of a sequence triangulates
//! the same way. Every other line (`vt`, `vn`, `g`, `o`, `s`, `usemtl`, comments, ...) is ignored.
//! Texture coordinates, normals, groups and materials are not kept.
//!
//! A UTF-8 byte-order mark at the start is skipped (line numbers stay those of the file). A file whose
//! last line is a `v` or `f` line without its newline is refused as truncated: a number cut short
//! (`3.14` written as `3.1`) would otherwise parse as a valid, wrong one.

use std::io::Write;

use super::scan::{Cursor, NumberProblem, parse_int, show};
use super::{MeshData, ReadError};
use crate::math::Vec3;

fn line_error(origin: &str, line: usize, reason: String) -> ReadError {
    ReadError::Line { origin: origin.to_string(), line, reason }
}

/// Parses OBJ text from `bytes`; `origin` names the source in errors.
///
/// Errors name the line of the first problem: a vertex with fewer than three numbers or a non-numeric,
/// NaN or infinite coordinate; a face with fewer than three vertices, a non-integer index, index 0, or an
/// index outside the vertices the file defines. A file without any vertex is an error (it is usually
/// an empty or half-written file), and so is one that ends inside a `v` or `f` line.
pub fn parse_obj(bytes: &[u8], origin: &str) -> Result<MeshData, ReadError> {
    let bytes = bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes);
    // A rough guess from the file size keeps reallocations rare without trusting any count in the file.
    let mut positions: Vec<Vec3> = Vec::with_capacity(bytes.len() / 64);
    let mut faces: Vec<[u32; 3]> = Vec::with_capacity(bytes.len() / 32);
    let mut polygon: Vec<u32> = Vec::with_capacity(8);
    // Positive indices may legally refer to vertices defined later; check the largest at the end.
    let mut largest: Option<(u64, usize)> = None;
    let mut c = Cursor::new(bytes, 1);
    while !c.at_end() {
        let line = c.line();
        let keyword = c.token();
        match keyword {
            b"v" => {
                let mut p = [0.0; 3];
                for (axis, slot) in p.iter_mut().enumerate() {
                    *slot = c.float().map_err(|(problem, tok)| {
                        let what = ["x", "y", "z"][axis];
                        let reason = match problem {
                            NumberProblem::Missing => {
                                format!("vertex has no {what} coordinate; a `v` line needs three numbers")
                            }
                            NumberProblem::NotNumeric => {
                                format!("vertex {what} coordinate {:?} is not a number", show(tok))
                            }
                            NumberProblem::NotFinite => {
                                format!("vertex {what} coordinate {:?} is not finite (NaN or out of range)", show(tok))
                            }
                        };
                        line_error(origin, line, reason)
                    })?;
                }
                positions.push(p);
            }
            b"f" => {
                polygon.clear();
                loop {
                    let tok = c.token();
                    if tok.is_empty() {
                        break;
                    }
                    let index = face_index(tok, positions.len(), &mut largest, line)
                        .map_err(|reason| line_error(origin, line, reason))?;
                    polygon.push(index);
                }
                if polygon.len() < 3 {
                    return Err(line_error(
                        origin,
                        line,
                        format!("face has {} vertices; a face needs at least 3", polygon.len()),
                    ));
                }
                let first = polygon[0];
                for pair in polygon[1..].windows(2) {
                    faces.push([first, pair[0], pair[1]]);
                }
            }
            _ => {}
        }
        c.next_line();
    }
    if let Some(line) = unterminated_data_line(bytes) {
        return Err(line_error(
            origin,
            line,
            "the file ends inside this line (no newline after it): it is truncated or still being written, \
             and its last number may be cut short"
                .into(),
        ));
    }
    if positions.is_empty() {
        return Err(ReadError::Content {
            origin: origin.to_string(),
            reason: "no vertices (`v` lines); the file is empty, truncated or not an OBJ file".into(),
        });
    }
    if let Some((index, line)) = largest
        && index > positions.len() as u64
    {
        return Err(line_error(
            origin,
            line,
            format!("face refers to vertex {index}, but the file defines only {} vertices", positions.len()),
        ));
    }
    Ok(MeshData { positions, faces })
}

/// The 1-based number of the last line if it is a `v` or `f` line without a newline after it.
fn unterminated_data_line(bytes: &[u8]) -> Option<usize> {
    if bytes.is_empty() || bytes.ends_with(b"\n") {
        return None;
    }
    let start = bytes.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
    let mut c = Cursor::new(&bytes[start..], 1);
    let keyword = c.token();
    (keyword == b"v" || keyword == b"f").then(|| bytes.iter().filter(|&&b| b == b'\n').count() + 1)
}

/// Resolves one `f` token (`v`, `v/vt`, `v//vn`, `v/vt/vn`) to a 0-based vertex index.
#[inline]
fn face_index(tok: &[u8], defined: usize, largest: &mut Option<(u64, usize)>, line: usize) -> Result<u32, String> {
    let vertex_part = match tok.iter().position(|&b| b == b'/') {
        Some(slash) => {
            let rest = &tok[slash + 1..];
            if !rest.iter().all(|&b| b.is_ascii_digit() || b == b'/' || b == b'-')
                || rest.iter().filter(|&&b| b == b'/').count() > 1
            {
                return Err(format!("face vertex {:?} is not of the form v, v/vt, v//vn or v/vt/vn", show(tok)));
            }
            &tok[..slash]
        }
        None => tok,
    };
    let Some(n) = parse_int(vertex_part) else {
        return Err(format!("face vertex {:?} is not an integer index (or is too large)", show(tok)));
    };
    let index = if n > 0 {
        let n = n as u64;
        if n > u64::from(u32::MAX) {
            return Err(format!("face vertex index {n} is too large (at most {})", u32::MAX));
        }
        if largest.is_none_or(|(l, _)| n > l) {
            *largest = Some((n, line));
        }
        n - 1
    } else if n < 0 {
        let back = n.unsigned_abs();
        if back > defined as u64 {
            return Err(format!(
                "face vertex index {n} reaches before the first vertex (only {defined} vertices so far)"
            ));
        }
        defined as u64 - back
    } else {
        return Err("face vertex index 0; OBJ indices start at 1 (or are negative, counting back)".into());
    };
    u32::try_from(index).map_err(|_| format!("face vertex index {n} is too large for this build (u32 indices)"))
}

/// Writes `positions` and `faces` (0-based) as OBJ text, coordinates in the shortest form that reads
/// back to the same `f64`.
pub fn write_obj(w: &mut impl Write, positions: &[Vec3], faces: &[[u32; 3]]) -> std::io::Result<()> {
    let mut w = std::io::BufWriter::new(w);
    for p in positions {
        writeln!(w, "v {:?} {:?} {:?}", p[0], p[1], p[2])?;
    }
    for f in faces {
        writeln!(w, "f {} {} {}", u64::from(f[0]) + 1, u64::from(f[1]) + 1, u64::from(f[2]) + 1)?;
    }
    w.flush()
}

/// Writes frames as `DIR/0000.obj`, `DIR/0001.obj`, ... (creating `DIR`): a recording `replay`, `segment`
/// and `watch` read.
pub fn write_obj_frames(dir: &std::path::Path, faces: &[[u32; 3]], frames: &[Vec<Vec3>]) -> std::io::Result<()> {
    std::fs::create_dir_all(dir)?;
    for (i, positions) in frames.iter().enumerate() {
        let mut f = std::fs::File::create(dir.join(format!("{i:04}.obj")))?;
        write_obj(&mut f, positions, faces)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(text: &str) -> ReadError {
        parse_obj(text.as_bytes(), "t.obj").unwrap_err()
    }

    fn line_of(e: &ReadError) -> usize {
        match e {
            ReadError::Line { line, .. } => *line,
            other => panic!("expected a line error, got {other:?}"),
        }
    }

    #[test]
    fn all_face_forms_and_negative_indices_fan_triangulate() {
        let text = "# square\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvn 0 0 1\n\
                    f 1 2 3 4\nf 1/1 2/1 3/1\nf 1//1 2//1 3//1\nf 1/1/1 2/1/1 3/1/1\nf -4 -3 -2 -1\n";
        let m = parse_obj(text.as_bytes(), "t.obj").unwrap();
        assert_eq!(m.positions.len(), 4);
        assert_eq!(m.faces, vec![[0, 1, 2], [0, 2, 3], [0, 1, 2], [0, 1, 2], [0, 1, 2], [0, 1, 2], [0, 2, 3]]);
    }

    #[test]
    fn crlf_and_extra_values_and_forward_references() {
        let m = parse_obj(b"f 1 2 3\r\nv 0 0 0 1\r\nv 1 0 0 0.5 0.5 0.5\r\nv 0 1 0\r\n", "t.obj").unwrap();
        assert_eq!(m.positions, vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]);
        assert_eq!(m.faces, vec![[0, 1, 2]]);
    }

    #[test]
    fn malformed_lines_are_named() {
        let v3 = "v 0 0 0\nv 1 0 0\nv 0 1 0\n";
        assert_eq!(line_of(&err("v 0 0\n")), 1);
        assert!(err("v 0 0\n").to_string().contains("no z coordinate"));
        assert!(err("\nv 0 abc 0\n").to_string().starts_with("t.obj:2: vertex y coordinate \"abc\""));
        assert!(err("v 0 nan 0\n").to_string().contains("not finite"));
        assert!(err("v 0 1e999 0\n").to_string().contains("not finite"));
        assert_eq!(line_of(&err(&format!("{v3}f 1 2 0\n"))), 4);
        assert!(err(&format!("{v3}f 1 2 0\n")).to_string().contains("index 0"));
        assert!(err(&format!("{v3}f 1 2 9\n")).to_string().contains("refers to vertex 9"));
        assert_eq!(line_of(&err(&format!("{v3}f 1 2 3\nf 1 2 9\nf 1 2 3\n"))), 5);
        assert!(err(&format!("{v3}f 1 2 -4\n")).to_string().contains("before the first vertex"));
        assert!(err(&format!("{v3}f 1 2\n")).to_string().contains("face has 2 vertices"));
        assert!(err(&format!("{v3}f 1 2 x\n")).to_string().contains("not an integer"));
        assert!(err(&format!("{v3}f 1 2 3/a\n")).to_string().contains("not of the form"));
        assert!(err(&format!("{v3}f 1 2 99999999999\n")).to_string().contains("too large"));
        assert!(matches!(err(""), ReadError::Content { .. }));
        // Cut inside the last z coordinate: refused, naming the line.
        assert_eq!(line_of(&err("v 0 0 0\nv 1 0 0\nv 0 1 3.1")), 3);
        assert!(err("v 0 0 0\nv 1 0 0\nv 0 1 3.1").to_string().contains("truncated"));
        assert_eq!(line_of(&err(&format!("{v3}f 1 2 3"))), 4);
        // A last comment or blank without newline is fine.
        assert!(parse_obj(format!("{v3}f 1 2 3\n# end").as_bytes(), "t.obj").is_ok());
        assert!(matches!(err("# nothing\nvt 0 0\n"), ReadError::Content { .. }));
    }

    #[test]
    fn a_byte_order_mark_is_skipped_and_lines_keep_their_numbers() {
        let m = parse_obj(b"\xEF\xBB\xBFv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "t.obj").unwrap();
        assert_eq!(m.positions.len(), 3);
        assert_eq!(line_of(&err("\u{feff}v 0 0 0\nv 1 0 0\nv 0 x 0\n")), 3);
    }

    #[test]
    fn written_obj_reads_back_exactly() {
        let positions = vec![[0.1, -2.5e-7, 1e300], [1.0 / 3.0, 0.0, -0.0], [f64::MIN_POSITIVE, 7.0, 8.0]];
        let faces = vec![[0, 1, 2], [2, 1, 0]];
        let mut out = Vec::new();
        write_obj(&mut out, &positions, &faces).unwrap();
        let m = parse_obj(&out, "w.obj").unwrap();
        assert_eq!(m.positions, positions);
        assert_eq!(m.faces, faces);
    }
}
