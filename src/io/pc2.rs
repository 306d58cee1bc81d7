//! PC2 point caches (the format of 3ds Max and Blender's point cache exporters): the header
//! ([`Pc2Header`]), an in-memory reader ([`parse_pc2`]), a lazy file reader that holds one frame at a
//! time ([`Pc2File`]) and the writer ([`write_pc2`]).
//!
//! Layout (little-endian): `"POINTCACHE2\0"` (12 bytes), `i32` version (1), `i32` point count, `f32`
//! start, `f32` sample rate, `i32` sample count (32 bytes in all), then `samples × points × 3` `f32`.
//! A PC2 file carries positions only; the faces come from an OBJ or PLY of the same vertices.
//!
//! Time stamps: as 3ds Max and Blender write the header, `start` is the first sample's frame and
//! `sample_rate` the frames between samples (1 = every frame, 0.5 = twice a frame), so sample `k` is at frame
//! `start + k · sample_rate`, i.e. `(start + k · sample_rate) / fps` seconds with `fps` = `input.fps`.

use std::fs::File;
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::Path;

use super::ReadError;
use crate::math::Vec3;

/// Size of the PC2 header in bytes.
pub const HEADER_LEN: usize = 32;
const SIGNATURE: &[u8; 12] = b"POINTCACHE2\0";

/// The PC2 header.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pc2Header {
    /// Vertices per sample.
    pub points: u32,
    /// Time of the first sample (seconds).
    pub start: f32,
    /// Samples per second.
    pub sample_rate: f32,
    /// Number of samples (frames).
    pub samples: u32,
}

impl Pc2Header {
    /// Decodes and checks the 32-byte header at the start of `bytes`.
    pub fn parse(bytes: &[u8], origin: &str) -> Result<Pc2Header, ReadError> {
        let berr = |offset: u64, reason: String| ReadError::Byte { origin: origin.to_string(), offset, reason };
        if bytes.len() < HEADER_LEN {
            return Err(berr(
                bytes.len() as u64,
                format!("file ends inside the {HEADER_LEN}-byte PC2 header (truncated or not a PC2 file)"),
            ));
        }
        if &bytes[..12] != SIGNATURE {
            return Err(berr(0, "not a PC2 file: it does not start with \"POINTCACHE2\\0\"".into()));
        }
        let i32_at = |o: usize| i32::from_le_bytes([bytes[o], bytes[o + 1], bytes[o + 2], bytes[o + 3]]);
        let f32_at = |o: usize| f32::from_le_bytes([bytes[o], bytes[o + 1], bytes[o + 2], bytes[o + 3]]);
        let version = i32_at(12);
        if version != 1 {
            return Err(berr(12, format!("PC2 version {version}; only version 1 exists")));
        }
        let points = i32_at(16);
        let start = f32_at(20);
        let sample_rate = f32_at(24);
        let samples = i32_at(28);
        if points <= 0 {
            return Err(berr(16, format!("point count {points}; a PC2 cache needs at least one point per sample")));
        }
        if !start.is_finite() {
            return Err(berr(20, format!("start time {start} is not finite")));
        }
        if !(sample_rate.is_finite() && sample_rate > 0.0) {
            return Err(berr(24, format!("sample rate {sample_rate} must be a positive number (frames per sample)")));
        }
        if samples < 0 {
            return Err(berr(28, format!("negative sample count {samples}")));
        }
        Ok(Pc2Header { points: points as u32, start, sample_rate, samples: samples as u32 })
    }

    /// Bytes of one sample.
    pub fn frame_len(&self) -> u64 {
        u64::from(self.points) * 12
    }

    /// Byte offset of sample `k`.
    pub fn frame_offset(&self, k: u32) -> u64 {
        // Saturating: a corrupt header may promise more bytes than a u64 counts (never a real file).
        (HEADER_LEN as u64).saturating_add(u64::from(k).saturating_mul(self.frame_len()))
    }

    /// Time stamp of sample `k` in seconds at `fps` frames per second: `(start + k · sample_rate) / fps`.
    pub fn time(&self, k: u64, fps: f64) -> f64 {
        (f64::from(self.start) + k as f64 * f64::from(self.sample_rate)) / fps
    }

    /// The header's 32 bytes.
    pub fn to_bytes(&self) -> [u8; HEADER_LEN] {
        let mut b = [0u8; HEADER_LEN];
        b[..12].copy_from_slice(SIGNATURE);
        b[12..16].copy_from_slice(&1i32.to_le_bytes());
        b[16..20].copy_from_slice(&self.points.to_le_bytes());
        b[20..24].copy_from_slice(&self.start.to_le_bytes());
        b[24..28].copy_from_slice(&self.sample_rate.to_le_bytes());
        b[28..32].copy_from_slice(&self.samples.to_le_bytes());
        b
    }
}

/// Decodes one sample's `points × 3` little-endian `f32` from `bytes` (exactly one sample long);
/// `offset` is the sample's byte offset in the file, for messages.
pub fn decode_frame(bytes: &[u8], offset: u64, sample: u32, origin: &str) -> Result<Vec<Vec3>, ReadError> {
    let mut out = Vec::with_capacity(bytes.len() / 12);
    for (v, chunk) in bytes.chunks_exact(12).enumerate() {
        let mut p = [0.0; 3];
        for (axis, c) in chunk.chunks_exact(4).enumerate() {
            let x = f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
            if !x.is_finite() {
                return Err(ReadError::Byte {
                    origin: origin.to_string(),
                    offset: offset + (v * 12 + axis * 4) as u64,
                    reason: format!("sample {sample}, vertex {v}: coordinate {} is not finite", ["x", "y", "z"][axis]),
                });
            }
            p[axis] = f64::from(x);
        }
        out.push(p);
    }
    Ok(out)
}

fn truncated(origin: &str, header: &Pc2Header, len: u64) -> ReadError {
    let complete = (len.saturating_sub(HEADER_LEN as u64)).checked_div(header.frame_len()).unwrap_or(0);
    ReadError::Byte {
        origin: origin.to_string(),
        offset: len,
        reason: format!(
            "file ends after {complete} complete samples; the header promises {} samples of {} points ({} bytes)",
            header.samples,
            header.points,
            header.frame_offset(header.samples)
        ),
    }
}

/// Parses a whole PC2 file held in memory: the header and every sample.
pub fn parse_pc2(bytes: &[u8], origin: &str) -> Result<(Pc2Header, Vec<Vec<Vec3>>), ReadError> {
    let header = Pc2Header::parse(bytes, origin)?;
    if (bytes.len() as u64) < header.frame_offset(header.samples) {
        return Err(truncated(origin, &header, bytes.len() as u64));
    }
    let len = header.frame_len() as usize;
    let mut frames = Vec::with_capacity(header.samples as usize);
    for k in 0..header.samples {
        let at = header.frame_offset(k) as usize;
        frames.push(decode_frame(&bytes[at..at + len], at as u64, k, origin)?);
    }
    Ok((header, frames))
}

/// Writes a PC2 file: `frames` (all of the same length), the first at frame `start`, one every `sample_rate`
/// frames.
/// Coordinates are stored as `f32` (the format's only type).
pub fn write_pc2(w: &mut impl Write, start: f32, sample_rate: f32, frames: &[Vec<Vec3>]) -> std::io::Result<()> {
    let invalid = |m: String| std::io::Error::new(std::io::ErrorKind::InvalidInput, m);
    let points = frames.first().map_or(0, Vec::len);
    if let Some((k, f)) = frames.iter().enumerate().find(|(_, f)| f.len() != points) {
        return Err(invalid(format!("write_pc2: frame {k} has {} points, frame 0 has {points}", f.len())));
    }
    let points = u32::try_from(points).ok().filter(|&p| p <= i32::MAX as u32);
    let samples = u32::try_from(frames.len()).ok().filter(|&s| s <= i32::MAX as u32);
    let (Some(points), Some(samples)) = (points, samples) else {
        return Err(invalid("write_pc2: too many points or samples for PC2's i32 counts".into()));
    };
    let header = Pc2Header { points, start, sample_rate, samples };
    let mut w = std::io::BufWriter::new(w);
    w.write_all(&header.to_bytes())?;
    for f in frames {
        for p in f {
            for &x in p {
                w.write_all(&(x as f32).to_le_bytes())?;
            }
        }
    }
    w.flush()
}

/// A PC2 file read lazily: the header at open, one sample per [`Pc2File::frame`] call.
#[derive(Debug)]
pub struct Pc2File {
    file: File,
    origin: String,
    header: Pc2Header,
    len: u64,
    buffer: Vec<u8>,
}

impl Pc2File {
    /// Opens `path` and reads its header.
    pub fn open(path: &Path) -> Result<Pc2File, ReadError> {
        let origin = path.display().to_string();
        let mut file = File::open(path).map_err(|e| ReadError::io(path, &e))?;
        let len = file.metadata().map_err(|e| ReadError::io(path, &e))?.len();
        let mut head = Vec::with_capacity(HEADER_LEN);
        (&mut file).take(HEADER_LEN as u64).read_to_end(&mut head).map_err(|e| ReadError::io(path, &e))?;
        let header = Pc2Header::parse(&head, &origin)?;
        Ok(Pc2File { file, origin, header, len, buffer: Vec::new() })
    }

    /// The header.
    pub fn header(&self) -> &Pc2Header {
        &self.header
    }

    /// The file name, as used in messages.
    pub fn origin(&self) -> &str {
        &self.origin
    }

    /// How many samples the file holds completely (fewer than the header's count if truncated).
    pub fn complete_samples(&self) -> u32 {
        let body = self.len.saturating_sub(HEADER_LEN as u64);
        match body.checked_div(self.header.frame_len()) {
            Some(n) => n.min(u64::from(self.header.samples)) as u32,
            None => self.header.samples,
        }
    }

    /// The error describing the missing samples of a truncated file.
    pub fn truncation_error(&self) -> ReadError {
        truncated(&self.origin, &self.header, self.len)
    }

    /// Reads sample `k`.
    pub fn frame(&mut self, k: u32) -> Result<Vec<Vec3>, ReadError> {
        if k >= self.complete_samples() {
            return Err(self.truncation_error());
        }
        let offset = self.header.frame_offset(k);
        let len = self.header.frame_len() as usize;
        self.buffer.resize(len, 0);
        let io = |e: std::io::Error| ReadError::Io { path: self.origin.clone(), reason: e.to_string() };
        self.file.seek(SeekFrom::Start(offset)).map_err(io)?;
        let io = |e: std::io::Error| ReadError::Io { path: self.origin.clone(), reason: e.to_string() };
        self.file.read_exact(&mut self.buffer).map_err(io)?;
        decode_frame(&self.buffer, offset, k, &self.origin)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_and_frames_round_trip_and_times() {
        let frames = vec![vec![[0.5, 1.0, -2.0], [3.0, 4.0, 5.0]], vec![[1.5, 2.0, -3.0], [0.25, 0.0, 0.0]]];
        let mut out = Vec::new();
        write_pc2(&mut out, 2.0, 4.0, &frames).unwrap();
        assert_eq!(out.len(), 32 + 2 * 2 * 12);
        let (h, back) = parse_pc2(&out, "a.pc2").unwrap();
        assert_eq!(h, Pc2Header { points: 2, start: 2.0, sample_rate: 4.0, samples: 2 });
        assert_eq!(back, frames);
        // Start at frame 2, a sample every 4 frames, 8 frames per second.
        assert_eq!(h.time(0, 8.0), 0.25);
        assert_eq!(h.time(3, 8.0), 1.75);
    }

    #[test]
    fn malformed_headers_and_bodies_name_the_byte() {
        let mut good = Vec::new();
        write_pc2(&mut good, 0.0, 30.0, &[vec![[0.0; 3]; 3]]).unwrap();
        let at = |bytes: &[u8]| match parse_pc2(bytes, "b.pc2").unwrap_err() {
            ReadError::Byte { offset, .. } => offset,
            e => panic!("{e:?}"),
        };
        assert_eq!(at(&good[..20]), 20);
        let mut sig = good.clone();
        sig[0] = b'X';
        assert_eq!(at(&sig), 0);
        let mut rate = good.clone();
        rate[24..28].copy_from_slice(&0f32.to_le_bytes());
        assert_eq!(at(&rate), 24);
        let mut neg = good.clone();
        neg[16..20].copy_from_slice(&(-1i32).to_le_bytes());
        assert_eq!(at(&neg), 16);
        // Regression (found by the pc2 fuzz target): zero points and 2^31 - 1 samples fit in 32 bytes
        // and used to allocate 2^31 frames.
        let mut empty = good[..32].to_vec();
        empty[16..20].copy_from_slice(&0i32.to_le_bytes());
        empty[28..32].copy_from_slice(&i32::MAX.to_le_bytes());
        assert_eq!(at(&empty), 16);
        // Regression (pc2 fuzz target): 2^31 - 1 samples of 2^31 - 1 points overflowed the offset arithmetic.
        let mut huge = good[..32].to_vec();
        huge[16..20].copy_from_slice(&i32::MAX.to_le_bytes());
        huge[28..32].copy_from_slice(&i32::MAX.to_le_bytes());
        assert_eq!(at(&huge), 32);
        assert_eq!(at(&good[..good.len() - 1]), good.len() as u64 - 1);
        let mut nan = good.clone();
        nan[32 + 12 + 4..32 + 12 + 8].copy_from_slice(&f32::NAN.to_le_bytes());
        assert_eq!(at(&nan), 48);
        assert!(parse_pc2(&nan, "b.pc2").unwrap_err().to_string().contains("vertex 1: coordinate y"));
    }
}
