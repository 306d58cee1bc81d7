//! BVH (Biovision hierarchy) motion capture: the [`Bvh`] data model, its parser ([`parse_bvh`]) and
//! the file reader ([`read_bvh`]).
//!
//! Owns the text format only: `HIERARCHY` with `ROOT` / `JOINT` / `End Site` blocks, `OFFSET`,
//! `CHANNELS` in any order and any subset of X/Y/Z position/rotation, and `MOTION` with `Frames:`,
//! `Frame Time:` and one line of channel values per frame. Every error names the origin and the
//! 1-based line. Forward kinematics lives in [`crate::motion::skeleton`]; nothing here computes poses.
//!
//! Several roots are accepted (each gets `parent: None`); joints are stored in declaration order,
//! which is also the order of their channels in a frame line.

use std::path::Path;

use crate::math::Vec3;

/// A coordinate axis of a channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Axis {
    /// X.
    X,
    /// Y.
    Y,
    /// Z.
    Z,
}

impl Axis {
    /// 0, 1 or 2.
    pub fn index(self) -> usize {
        match self {
            Axis::X => 0,
            Axis::Y => 1,
            Axis::Z => 2,
        }
    }
}

/// One animated degree of freedom of a joint.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Channel {
    /// Translation along an axis of the parent's frame, in file units. It *replaces* that coordinate
    /// of the joint's `OFFSET` (see [`crate::motion::skeleton`] for why).
    Position(Axis),
    /// Rotation about an axis, in degrees; rotations compose intrinsically in the listed order.
    Rotation(Axis),
}

impl Channel {
    fn parse(name: &str) -> Option<Channel> {
        let lower = name.to_ascii_lowercase();
        let (axis, kind) = lower.split_at_checked(1)?;
        let axis = match axis {
            "x" => Axis::X,
            "y" => Axis::Y,
            "z" => Axis::Z,
            _ => return None,
        };
        match kind {
            "position" => Some(Channel::Position(axis)),
            "rotation" => Some(Channel::Rotation(axis)),
            _ => None,
        }
    }
}

/// A joint of the hierarchy.
#[derive(Debug, Clone, PartialEq)]
pub struct Joint {
    /// Name as written after `ROOT` / `JOINT`.
    pub name: String,
    /// Index of the parent joint, `None` for a root.
    pub parent: Option<usize>,
    /// `OFFSET`: the joint's position in its parent's frame.
    pub offset: Vec3,
    /// `CHANNELS`, in the order the frame lines list their values.
    pub channels: Vec<Channel>,
    /// `OFFSET` of the joint's `End Site`, if it has one.
    pub end_site: Option<Vec3>,
}

/// A parsed BVH file.
#[derive(Debug, Clone, PartialEq)]
pub struct Bvh {
    /// Joints in declaration order (a parent always comes before its children).
    pub joints: Vec<Joint>,
    /// Seconds per frame (`Frame Time:`).
    pub frame_time: f64,
    /// Channel values per frame, in joint order then channel order (degrees for rotations).
    pub frames: Vec<Vec<f64>>,
}

impl Bvh {
    /// Total number of channels, i.e. values per frame line.
    pub fn channel_count(&self) -> usize {
        self.joints.iter().map(|j| j.channels.len()).sum()
    }

    /// Index of the first value of each joint's channels within a frame line.
    pub fn channel_starts(&self) -> Vec<usize> {
        let mut starts = Vec::with_capacity(self.joints.len());
        let mut at = 0;
        for joint in &self.joints {
            starts.push(at);
            at += joint.channels.len();
        }
        starts
    }

    /// Index of the joint called `name`, if any.
    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }
}

/// Why a BVH file cannot be used. Every parse error names the origin and the 1-based line.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BvhError {
    /// The file could not be read.
    #[error("cannot read BVH file {path}: {reason}")]
    Io {
        /// File path.
        path: String,
        /// OS error text.
        reason: String,
    },
    /// A keyword or token other than the one the grammar needs here.
    #[error("{origin}:{line}: expected {expected}, found {found:?}; check the HIERARCHY block's syntax")]
    Unexpected {
        /// File name.
        origin: String,
        /// 1-based line.
        line: usize,
        /// What the grammar needs.
        expected: String,
        /// What the file has.
        found: String,
    },
    /// The hierarchy or the motion header stops before the grammar is satisfied.
    #[error(
        "{origin}:{line}: the hierarchy ends here (MOTION or end of file) while expecting {expected}; a block is not closed or the file is truncated"
    )]
    UnexpectedEnd {
        /// File name.
        origin: String,
        /// The `MOTION` line, or the last line of the file.
        line: usize,
        /// What the grammar needs.
        expected: String,
    },
    /// A token that should be a finite number is not.
    #[error("{origin}:{line}: {token:?} is not a finite number (in {context})")]
    BadNumber {
        /// File name.
        origin: String,
        /// 1-based line.
        line: usize,
        /// The token.
        token: String,
        /// What the number was for.
        context: String,
    },
    /// A channel name other than `[XYZ]position` / `[XYZ]rotation`.
    #[error(
        "{origin}:{line}: unknown channel {name:?}; channels are Xposition, Yposition, Zposition, Xrotation, Yrotation, Zrotation"
    )]
    UnknownChannel {
        /// File name.
        origin: String,
        /// 1-based line.
        line: usize,
        /// The token.
        name: String,
    },
    /// A `CHANNELS` count above six (a joint has at most three position and three rotation channels).
    #[error("{origin}:{line}: CHANNELS {count}: a joint has at most 6 channels (X/Y/Z position and rotation)")]
    ChannelCount {
        /// File name.
        origin: String,
        /// 1-based line.
        line: usize,
        /// The count found.
        count: usize,
    },
    /// An `OFFSET` coordinate too large for the skeleton's arithmetic.
    #[error(
        "{origin}:{line}: OFFSET {axis} = {value:e} is out of range: |offset| must be at most {MAX_OFFSET:e} \
         (the units of the file, usually centimetres)"
    )]
    OffsetRange {
        /// File name.
        origin: String,
        /// 1-based line.
        line: usize,
        /// `x`, `y` or `z`.
        axis: &'static str,
        /// The value.
        value: f64,
    },
    /// The same channel listed twice for one joint.
    #[error("{origin}:{line}: joint {joint:?} lists channel {name} twice")]
    DuplicateChannel {
        /// File name.
        origin: String,
        /// 1-based line.
        line: usize,
        /// Joint name.
        joint: String,
        /// The repeated channel.
        name: String,
    },
    /// A joint with two `End Site` blocks.
    #[error("{origin}:{line}: joint {joint:?} has a second End Site; a joint has at most one")]
    DuplicateEndSite {
        /// File name.
        origin: String,
        /// 1-based line.
        line: usize,
        /// Joint name.
        joint: String,
    },
    /// A frame line with the wrong number of values.
    #[error("{origin}:{line}: frame {frame} has {found} values, the hierarchy declares {expected} channels")]
    FrameValueCount {
        /// File name.
        origin: String,
        /// 1-based line.
        line: usize,
        /// 0-based frame index.
        frame: usize,
        /// Channels declared.
        expected: usize,
        /// Values found.
        found: usize,
    },
    /// The number of frame lines differs from `Frames:`.
    #[error("{origin}:{line}: `Frames:` declares {declared} frames but the file has {found} frame lines")]
    FrameCount {
        /// File name.
        origin: String,
        /// Line of the `Frames:` declaration.
        line: usize,
        /// Declared count.
        declared: usize,
        /// Lines found.
        found: usize,
    },
    /// `Frame Time:` is not positive.
    #[error("{origin}:{line}: frame time {value} must be a positive number of seconds")]
    BadFrameTime {
        /// File name.
        origin: String,
        /// 1-based line.
        line: usize,
        /// The value.
        value: f64,
    },
    /// Joints nested deeper than [`MAX_DEPTH`].
    #[error("{origin}:{line}: joints nest deeper than {max} levels; a BVH skeleton this deep is not a skeleton")]
    TooDeep {
        /// File name.
        origin: String,
        /// 1-based line.
        line: usize,
        /// The limit.
        max: usize,
    },
    /// A pose was asked for a frame the file does not have.
    #[error("frame {frame} does not exist: the motion has {frames} frames")]
    FrameOutOfRange {
        /// Requested frame.
        frame: usize,
        /// Frame count.
        frames: usize,
    },
    /// A frame's value row is shorter than the channels (only for a hand-built [`Bvh`]).
    #[error("frame {frame} has {found} values, the joints have {expected} channels")]
    FrameLength {
        /// Frame index.
        frame: usize,
        /// Channels declared.
        expected: usize,
        /// Values present.
        found: usize,
    },
}

/// Deepest joint nesting accepted (the parser recurses once per level).
pub const MAX_DEPTH: usize = 256;

/// Reads and parses the BVH file at `path`.
pub fn read_bvh(path: impl AsRef<Path>) -> Result<Bvh, BvhError> {
    let path = path.as_ref();
    let text = std::fs::read_to_string(path)
        .map_err(|e| BvhError::Io { path: path.display().to_string(), reason: e.to_string() })?;
    parse_bvh(&text, &path.display().to_string())
}

/// Parses BVH text; `origin` (usually the file name) prefixes every error message.
pub fn parse_bvh(text: &str, origin: &str) -> Result<Bvh, BvhError> {
    let lines: Vec<&str> = text.lines().collect();
    let mut tokens = Tokens::new(&lines, origin);
    let joints = parse_hierarchy(&mut tokens)?;
    let (frame_time, frames) = parse_motion(&mut tokens, &lines, &joints)?;
    Ok(Bvh { joints, frame_time, frames })
}

/// Whitespace-separated tokens of the hierarchy part (braces split off), each with its 1-based line.
struct Tokens<'a> {
    origin: &'a str,
    tokens: Vec<(&'a str, usize)>,
    at: usize,
    /// 0-based index of the `MOTION` line, or `lines.len()` if there is none.
    motion_line: usize,
    last_line: usize,
}

impl<'a> Tokens<'a> {
    fn new(lines: &[&'a str], origin: &'a str) -> Self {
        let mut tokens = Vec::new();
        let mut motion_line = lines.len();
        for (index, line) in lines.iter().enumerate() {
            if line.split_whitespace().next().is_some_and(|t| t.eq_ignore_ascii_case("MOTION")) {
                motion_line = index;
                break;
            }
            for word in line.split_whitespace() {
                split_braces(word, index + 1, &mut tokens);
            }
        }
        Self { origin, tokens, at: 0, motion_line, last_line: (motion_line + 1).min(lines.len()).max(1) }
    }

    fn next(&mut self, expected: &str) -> Result<(&'a str, usize), BvhError> {
        match self.tokens.get(self.at) {
            Some(&t) => {
                self.at += 1;
                Ok(t)
            }
            None => Err(BvhError::UnexpectedEnd {
                origin: self.origin.to_string(),
                line: self.last_line,
                expected: expected.to_string(),
            }),
        }
    }

    fn peek(&self) -> Option<(&'a str, usize)> {
        self.tokens.get(self.at).copied()
    }

    fn expect(&mut self, keyword: &str) -> Result<usize, BvhError> {
        let (token, line) = self.next(&format!("{keyword:?}"))?;
        if token.eq_ignore_ascii_case(keyword) {
            Ok(line)
        } else {
            Err(self.unexpected(line, &format!("{keyword:?}"), token))
        }
    }

    fn number(&mut self, context: &str) -> Result<f64, BvhError> {
        let (token, line) = self.next(&format!("a number ({context})"))?;
        parse_number(token).ok_or_else(|| BvhError::BadNumber {
            origin: self.origin.to_string(),
            line,
            token: token.to_string(),
            context: context.to_string(),
        })
    }

    fn count(&mut self, context: &str) -> Result<(usize, usize), BvhError> {
        let (token, line) = self.next(&format!("a count ({context})"))?;
        match token.parse::<usize>() {
            Ok(n) => Ok((n, line)),
            Err(_) => Err(self.unexpected(line, &format!("a non-negative integer ({context})"), token)),
        }
    }

    fn unexpected(&self, line: usize, expected: &str, found: &str) -> BvhError {
        BvhError::Unexpected {
            origin: self.origin.to_string(),
            line,
            expected: expected.to_string(),
            found: found.to_string(),
        }
    }
}

/// Splits `{` and `}` off a whitespace-separated word (`{` glued to a name is common in hand edits).
fn split_braces<'a>(word: &'a str, line: usize, out: &mut Vec<(&'a str, usize)>) {
    let mut rest = word;
    while !rest.is_empty() {
        match rest.find(['{', '}']) {
            Some(0) => {
                out.push((&rest[..1], line));
                rest = &rest[1..];
            }
            Some(i) => {
                out.push((&rest[..i], line));
                rest = &rest[i..];
            }
            None => {
                out.push((rest, line));
                rest = "";
            }
        }
    }
}

/// A finite number, or `None`.
fn parse_number(token: &str) -> Option<f64> {
    fast_float2::parse::<f64, _>(token).ok().filter(|x| x.is_finite())
}

fn parse_hierarchy(tokens: &mut Tokens<'_>) -> Result<Vec<Joint>, BvhError> {
    tokens.expect("HIERARCHY")?;
    let mut joints = Vec::new();
    let mut any_root = false;
    while let Some((token, line)) = tokens.peek() {
        if !token.eq_ignore_ascii_case("ROOT") {
            return Err(tokens.unexpected(line, "\"ROOT\" or \"MOTION\"", token));
        }
        tokens.next("ROOT")?;
        parse_joint(tokens, &mut joints)?;
        any_root = true;
    }
    if !any_root {
        return Err(BvhError::UnexpectedEnd {
            origin: tokens.origin.to_string(),
            line: tokens.last_line,
            expected: "\"ROOT\"".to_string(),
        });
    }
    Ok(joints)
}

/// Parses a root joint after its `ROOT` keyword, with all its descendants. Iterative (an explicit
/// stack of open joints), so that nesting depth costs heap, not stack.
fn parse_joint(tokens: &mut Tokens<'_>, joints: &mut Vec<Joint>) -> Result<(), BvhError> {
    let mut open = vec![joint_header(tokens, None, joints)?];
    while let Some(&index) = open.last() {
        let (token, line) = tokens.next("\"JOINT\", \"End Site\" or \"}\"")?;
        if token == "}" {
            open.pop();
        } else if token.eq_ignore_ascii_case("JOINT") {
            if open.len() >= MAX_DEPTH {
                return Err(BvhError::TooDeep { origin: tokens.origin.to_string(), line, max: MAX_DEPTH });
            }
            open.push(joint_header(tokens, Some(index), joints)?);
        } else if token.eq_ignore_ascii_case("End") {
            tokens.expect("Site")?;
            tokens.expect("{")?;
            tokens.expect("OFFSET")?;
            let end = offset(tokens)?;
            tokens.expect("}")?;
            if joints[index].end_site.is_some() {
                return Err(BvhError::DuplicateEndSite {
                    origin: tokens.origin.to_string(),
                    line,
                    joint: joints[index].name.clone(),
                });
            }
            joints[index].end_site = Some(end);
        } else {
            return Err(tokens.unexpected(line, "\"JOINT\", \"End Site\" or \"}\"", token));
        }
    }
    Ok(())
}

/// The largest `OFFSET` coordinate accepted: far beyond any real skeleton, far below where squared
/// lengths overflow.
pub const MAX_OFFSET: f64 = 1e9;

/// Reads the three `OFFSET` numbers, each within [`MAX_OFFSET`].
fn offset(tokens: &mut Tokens<'_>) -> Result<[f64; 3], BvhError> {
    let mut out = [0.0; 3];
    for (slot, axis) in out.iter_mut().zip(["x", "y", "z"]) {
        let line = tokens.peek().map_or(tokens.last_line, |(_, l)| l);
        *slot = tokens.number(&format!("OFFSET {axis}"))?;
        if slot.abs() > MAX_OFFSET {
            return Err(BvhError::OffsetRange { origin: tokens.origin.to_string(), line, axis, value: *slot });
        }
    }
    Ok(out)
}

/// Parses a joint's name, `{`, `OFFSET` and optional `CHANNELS`; appends the joint and returns its index.
fn joint_header(tokens: &mut Tokens<'_>, parent: Option<usize>, joints: &mut Vec<Joint>) -> Result<usize, BvhError> {
    let (name, line) = tokens.next("a joint name")?;
    if name == "{" || name == "}" {
        return Err(tokens.unexpected(line, "a joint name", name));
    }
    tokens.expect("{")?;
    tokens.expect("OFFSET")?;
    let offset = offset(tokens)?;
    let mut channels = Vec::new();
    if tokens.peek().is_some_and(|(t, _)| t.eq_ignore_ascii_case("CHANNELS")) {
        tokens.next("CHANNELS")?;
        let (count, line) = tokens.count("number of channels")?;
        if count > 6 {
            return Err(BvhError::ChannelCount { origin: tokens.origin.to_string(), line, count });
        }
        for _ in 0..count {
            let (token, line) = tokens.next("a channel name")?;
            let channel = Channel::parse(token).ok_or_else(|| BvhError::UnknownChannel {
                origin: tokens.origin.to_string(),
                line,
                name: token.to_string(),
            })?;
            if channels.contains(&channel) {
                return Err(BvhError::DuplicateChannel {
                    origin: tokens.origin.to_string(),
                    line,
                    joint: name.to_string(),
                    name: token.to_string(),
                });
            }
            channels.push(channel);
        }
    }
    joints.push(Joint { name: name.to_string(), parent, offset, channels, end_site: None });
    Ok(joints.len() - 1)
}

/// Parses `MOTION`, `Frames:`, `Frame Time:` and the frame lines.
fn parse_motion(tokens: &mut Tokens<'_>, lines: &[&str], joints: &[Joint]) -> Result<(f64, Vec<Vec<f64>>), BvhError> {
    let origin = tokens.origin;
    let last_line = lines.len().max(1);
    if tokens.motion_line >= lines.len() {
        return Err(BvhError::UnexpectedEnd {
            origin: origin.to_string(),
            line: last_line,
            expected: "\"MOTION\"".into(),
        });
    }
    // Header lines after MOTION, skipping blank ones; tokens on the MOTION line itself are not allowed.
    let mut index = tokens.motion_line + 1;
    let mut header = |what: &str| -> Result<(usize, Vec<&str>), BvhError> {
        while index < lines.len() && lines[index].trim().is_empty() {
            index += 1;
        }
        if index >= lines.len() {
            return Err(BvhError::UnexpectedEnd { origin: origin.to_string(), line: last_line, expected: what.into() });
        }
        let words: Vec<&str> = lines[index].split_whitespace().collect();
        index += 1;
        Ok((index, words))
    };
    let (frames_line, words) = header("\"Frames: N\"")?;
    let declared = match words.as_slice() {
        [key, n] if key.eq_ignore_ascii_case("Frames:") => n.parse::<usize>().ok(),
        [key, colon, n] if key.eq_ignore_ascii_case("Frames") && *colon == ":" => n.parse::<usize>().ok(),
        _ => None,
    };
    let declared = declared.ok_or_else(|| BvhError::Unexpected {
        origin: origin.to_string(),
        line: frames_line,
        expected: "\"Frames: N\"".into(),
        found: words.join(" "),
    })?;
    let (time_line, words) = header("\"Frame Time: SECONDS\"")?;
    let time_token = match words.as_slice() {
        [a, b, t] if a.eq_ignore_ascii_case("Frame") && b.eq_ignore_ascii_case("Time:") => Some(*t),
        _ => None,
    };
    let time_token = time_token.ok_or_else(|| BvhError::Unexpected {
        origin: origin.to_string(),
        line: time_line,
        expected: "\"Frame Time: SECONDS\"".into(),
        found: words.join(" "),
    })?;
    let frame_time = parse_number(time_token).ok_or_else(|| BvhError::BadNumber {
        origin: origin.to_string(),
        line: time_line,
        token: time_token.to_string(),
        context: "Frame Time".into(),
    })?;
    if frame_time <= 0.0 {
        return Err(BvhError::BadFrameTime { origin: origin.to_string(), line: time_line, value: frame_time });
    }
    let expected: usize = joints.iter().map(|j| j.channels.len()).sum();
    let mut frames = Vec::with_capacity(declared.min(1 << 20));
    for (offset, line) in lines[index..].iter().enumerate() {
        let line_number = index + offset + 1;
        if line.trim().is_empty() {
            continue;
        }
        let mut values = Vec::with_capacity(expected);
        for token in line.split_whitespace() {
            let value = parse_number(token).ok_or_else(|| BvhError::BadNumber {
                origin: origin.to_string(),
                line: line_number,
                token: token.to_string(),
                context: format!("frame {}", frames.len()),
            })?;
            values.push(value);
        }
        if values.len() != expected {
            return Err(BvhError::FrameValueCount {
                origin: origin.to_string(),
                line: line_number,
                frame: frames.len(),
                expected,
                found: values.len(),
            });
        }
        frames.push(values);
    }
    if frames.len() != declared {
        return Err(BvhError::FrameCount {
            origin: origin.to_string(),
            line: frames_line,
            declared,
            found: frames.len(),
        });
    }
    Ok((frame_time, frames))
}
