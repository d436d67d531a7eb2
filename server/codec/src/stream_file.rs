//! The stream file (`.rgst`): a header with the skeleton's names and the layout, then the
//! frames of one chain with their ticks. What `rigstream codec encode` writes and the test
//! vectors use.
//!
//! ```text
//! "RGST"  u8 file_version  f32 hz
//! u16 joint_count  { u16 len, utf8 name } × joint_count
//! u16 morph_count  { u16 len, utf8 name } × morph_count
//! u32 layout_len   layout bytes
//! u32 frame_count  { varint tick, u32 len, frame bytes } × frame_count
//! ```
//! All integers little-endian.

use std::sync::Arc;

use crate::CodecError;
use crate::bytes::{ByteReader, put_varint};
use crate::decoder::{DecodedPose, Decoder};
use crate::layout::Layout;
use crate::state::MAX_FRAME_BYTES;

/// The stream file format version written by this crate.
pub const FILE_VERSION: u8 = 1;
/// Most frames a stream file may hold.
pub const MAX_STREAM_FRAMES: usize = 1 << 20;
/// Longest joint or morph name, in bytes.
pub const MAX_NAME_BYTES: usize = 256;
/// The magic bytes at the start of a stream file.
pub const MAGIC: &[u8; 4] = b"RGST";

/// A parsed stream file. Frames are kept encoded; [`StreamFile::decode_all`] decodes them.
#[derive(Debug, Clone, PartialEq)]
pub struct StreamFile {
    /// Frames per second the stream was sampled at.
    pub hz: f32,
    /// One name per joint of the layout.
    pub joint_names: Vec<String>,
    /// One name per morph weight of the layout.
    pub morph_names: Vec<String>,
    /// The layout.
    pub layout: Arc<Layout>,
    /// `(tick, frame bytes)` in order.
    pub frames: Vec<(u64, Vec<u8>)>,
}

impl StreamFile {
    /// Serialises the file.
    pub fn write(&self) -> Vec<u8> {
        let mut out = Vec::new();
        out.extend_from_slice(MAGIC);
        out.push(FILE_VERSION);
        out.extend_from_slice(&self.hz.to_le_bytes());
        for names in [&self.joint_names, &self.morph_names] {
            out.extend_from_slice(&(names.len() as u16).to_le_bytes());
            for n in names {
                out.extend_from_slice(&(n.len() as u16).to_le_bytes());
                out.extend_from_slice(n.as_bytes());
            }
        }
        let mut layout = Vec::new();
        self.layout.write(&mut layout);
        out.extend_from_slice(&(layout.len() as u32).to_le_bytes());
        out.extend_from_slice(&layout);
        out.extend_from_slice(&(self.frames.len() as u32).to_le_bytes());
        for (tick, f) in &self.frames {
            put_varint(&mut out, *tick);
            out.extend_from_slice(&(f.len() as u32).to_le_bytes());
            out.extend_from_slice(f);
        }
        out
    }

    /// Parses a stream file (structure, names and layout; frames are decoded by
    /// [`StreamFile::decode_all`]).
    ///
    /// # Errors
    /// [`CodecError::BadMagic`], [`CodecError::UnsupportedVersion`],
    /// [`CodecError::Truncated`], [`CodecError::LimitExceeded`], [`CodecError::Malformed`].
    pub fn read(bytes: &[u8]) -> Result<StreamFile, CodecError> {
        let mut r = ByteReader::new(bytes);
        let hz = read_header(&mut r)?;
        let [joint_names, morph_names] = read_names(&mut r)?;
        let layout = read_layout(&mut r, &joint_names, &morph_names)?;
        let frames = read_frames(&mut r)?;
        if r.remaining() != 0 {
            return Err(CodecError::Malformed(format!(
                "{} bytes after the last frame",
                r.remaining()
            )));
        }
        Ok(StreamFile {
            hz,
            joint_names,
            morph_names,
            layout: Arc::new(layout),
            frames,
        })
    }

    /// Decodes every frame in order.
    ///
    /// # Errors
    /// The first frame's [`CodecError`] (prefixed by nothing: the frame index is in the
    /// message of [`CodecError::Malformed`] only when the decoder puts it there).
    pub fn decode_all(&self) -> Result<Vec<(u64, DecodedPose)>, CodecError> {
        let mut dec = Decoder::new(self.layout.clone());
        let mut pose = DecodedPose::new(&self.layout);
        let mut out = Vec::with_capacity(self.frames.len());
        for (tick, f) in &self.frames {
            dec.decode(*tick, f)?;
            dec.pose(&mut pose)?;
            out.push((*tick, pose.clone()));
        }
        Ok(out)
    }
}

/// The header: the magic bytes, the file version and the sample rate, which it returns.
fn read_header(r: &mut ByteReader<'_>) -> Result<f32, CodecError> {
    if r.take(4, "magic").map_err(|_| CodecError::BadMagic)? != MAGIC {
        return Err(CodecError::BadMagic);
    }
    let version = r.u8("file version")?;
    if version == 0 || version > FILE_VERSION {
        return Err(CodecError::UnsupportedVersion {
            what: "stream file",
            got: version,
            supported: FILE_VERSION,
        });
    }
    let hz = r.f32("hz")?;
    if !(hz.is_finite() && hz > 0.0 && hz <= 10_000.0) {
        return Err(CodecError::Malformed(format!(
            "sample rate {hz} Hz is not in (0, 10000]"
        )));
    }
    Ok(hz)
}

/// The joint names, then the morph names: each list a count and length-prefixed UTF-8.
fn read_names(r: &mut ByteReader<'_>) -> Result<[Vec<String>; 2], CodecError> {
    let mut lists = [Vec::new(), Vec::new()];
    for (li, list) in lists.iter_mut().enumerate() {
        let what = if li == 0 {
            "joint names"
        } else {
            "morph names"
        };
        let count = r.u16(what)? as usize;
        for _ in 0..count {
            let len = r.u16("name length")? as usize;
            if len > MAX_NAME_BYTES {
                return Err(CodecError::LimitExceeded {
                    what: "name length",
                    got: len as u64,
                    max: MAX_NAME_BYTES as u64,
                });
            }
            let b = r.take(len, "name")?;
            let s = std::str::from_utf8(b)
                .map_err(|_| CodecError::Malformed(format!("{what}: name is not UTF-8")))?;
            list.push(s.to_owned());
        }
    }
    Ok(lists)
}

/// The layout, length-prefixed, with one name per joint and per morph weight.
fn read_layout(
    r: &mut ByteReader<'_>,
    joint_names: &[String],
    morph_names: &[String],
) -> Result<Layout, CodecError> {
    let layout_len = r.u32("layout length")? as usize;
    let layout_bytes = r.take(layout_len, "layout")?;
    let mut lr = ByteReader::new(layout_bytes);
    let layout = Layout::read(&mut lr)?;
    if lr.remaining() != 0 {
        return Err(CodecError::Malformed(format!(
            "{} bytes after the layout",
            lr.remaining()
        )));
    }
    if joint_names.len() != layout.joint_count() || morph_names.len() != layout.morph_defaults.len()
    {
        return Err(CodecError::Malformed(format!(
            "{} joint and {} morph names for a layout of {} joints and {} morph weights",
            joint_names.len(),
            morph_names.len(),
            layout.joint_count(),
            layout.morph_defaults.len()
        )));
    }
    Ok(layout)
}

/// The frames: a count, then each frame's tick (increasing) and length-prefixed bytes.
fn read_frames(r: &mut ByteReader<'_>) -> Result<Vec<(u64, Vec<u8>)>, CodecError> {
    let count = r.u32("frame count")? as usize;
    if count > MAX_STREAM_FRAMES {
        return Err(CodecError::LimitExceeded {
            what: "frame count",
            got: count as u64,
            max: MAX_STREAM_FRAMES as u64,
        });
    }
    let mut frames = Vec::with_capacity(count.min(r.remaining() / 5 + 1));
    let mut last: Option<u64> = None;
    for _ in 0..count {
        let tick = r.varint("frame tick")?;
        if last.is_some_and(|l| tick <= l) {
            return Err(CodecError::Malformed(format!(
                "frame ticks must increase: {tick} after {}",
                last.unwrap_or(0)
            )));
        }
        last = Some(tick);
        let len = r.u32("frame length")? as usize;
        if len > MAX_FRAME_BYTES {
            return Err(CodecError::LimitExceeded {
                what: "frame size in bytes",
                got: len as u64,
                max: MAX_FRAME_BYTES as u64,
            });
        }
        frames.push((tick, r.take(len, "frame")?.to_vec()));
    }
    Ok(frames)
}
