//! BVH (Biovision hierarchy) import: HIERARCHY with per-joint channel lists in any of the six
//! rotation orders, End Sites, and the MOTION block, into a skeleton and one clip.
//!
//! Conventions (the same as three.js's BVHLoader, Blender and bvhio): rotation channels
//! compose intrinsically in the order listed (`Zrotation Xrotation Yrotation` is
//! `Rz·Rx·Ry`); position channels replace the joint's OFFSET on the axes they name. End Sites
//! become leaf joints named `<parent>_EndSite`. Lengths are multiplied by `unit_scale`
//! (metres per file unit).

use rigstream_anim::glam::{DQuat, DVec3, Quat, Vec3};
use rigstream_anim::{
    AnimError, Clip, Interpolation, MAX_JOINTS, NO_PARENT, Skeleton, Track, Transform,
};

use crate::{Asset, AssetError, AssetFormat, Limits};

#[derive(Debug, Clone, Copy, PartialEq)]
enum Channel {
    Pos(usize),
    Rot(usize),
}

/// Deepest joint nesting accepted (real rigs nest well under 100; the parser recurses).
pub const MAX_DEPTH: usize = 256;

struct Joint {
    name: String,
    parent: u16,
    offset: DVec3,
    channels: Vec<Channel>,
    end_site: bool,
}

struct Tokens<'a> {
    file: &'a str,
    iter: std::iter::Peekable<Box<dyn Iterator<Item = (usize, &'a str)> + 'a>>,
    line: usize,
}

impl<'a> Tokens<'a> {
    fn new(file: &'a str, text: &'a str) -> Self {
        let it: Box<dyn Iterator<Item = (usize, &'a str)> + 'a> = Box::new(
            text.lines()
                .enumerate()
                .flat_map(|(i, l)| l.split_whitespace().map(move |t| (i + 1, t))),
        );
        Self {
            file,
            iter: it.peekable(),
            line: 1,
        }
    }

    fn err(&self, detail: impl Into<String>) -> AssetError {
        AssetError::Bvh {
            file: self.file.to_string(),
            line: self.line,
            detail: detail.into(),
        }
    }

    fn next(&mut self, what: &str) -> Result<&'a str, AssetError> {
        match self.iter.next() {
            Some((line, t)) => {
                self.line = line;
                Ok(t)
            }
            None => Err(self.err(format!("unexpected end of file, expected {what}"))),
        }
    }

    fn peek(&mut self) -> Option<&'a str> {
        self.iter.peek().map(|(_, t)| *t)
    }

    fn expect(&mut self, word: &str) -> Result<(), AssetError> {
        let t = self.next(word)?;
        if t.eq_ignore_ascii_case(word) {
            Ok(())
        } else {
            Err(self.err(format!("expected `{word}`, found `{}`", clip_str(t))))
        }
    }

    fn number(&mut self, what: &str) -> Result<f64, AssetError> {
        let t = self.next(what)?;
        match t.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            _ => Err(self.err(format!(
                "expected a finite number for {what}, found `{}`",
                clip_str(t)
            ))),
        }
    }
}

fn clip_str(s: &str) -> String {
    s.chars().take(40).collect()
}

/// Imports a BVH file's text. `name` is used in errors and as the clip name (its stem).
///
/// # Errors
/// [`AssetError::Bvh`] with the line for malformed text, [`AssetError::TooLarge`] past a
/// limit, [`AssetError::Anim`] if the result is not valid animation data.
pub fn import_bvh(
    name: &str,
    bytes: &[u8],
    unit_scale: f32,
    limits: &Limits,
) -> Result<Asset, AssetError> {
    // Stage 1: the file's size, the unit scale, and the bytes as text.
    let text = checked_text(name, bytes, unit_scale, limits)?;
    let mut tok = Tokens::new(name, text);
    // Stage 2: the HIERARCHY block, every ROOT in turn.
    let joints = parse_hierarchy(&mut tok)?;
    // Stage 3: the MOTION block, every channel value of every frame.
    let motion = parse_motion(&mut tok, &joints, limits)?;
    // Stage 4: the skeleton and its one clip.
    build(name, &joints, &motion, unit_scale as f64)
}

/// The MOTION block: how many frames, how far apart, and every channel value, frame-major
/// in the order the HIERARCHY lists the channels.
struct Motion {
    frames: usize,
    frame_time: f64,
    values: Vec<f64>,
}

/// `bytes` as text, once its size and `unit_scale` are acceptable.
fn checked_text<'a>(
    name: &str,
    bytes: &'a [u8],
    unit_scale: f32,
    limits: &Limits,
) -> Result<&'a str, AssetError> {
    if bytes.len() as u64 > limits.max_file_bytes {
        return Err(AssetError::TooLarge {
            file: name.into(),
            what: "file size",
            limit: limits.max_file_bytes,
            got: bytes.len() as u64,
        });
    }
    if !(unit_scale.is_finite() && unit_scale > 0.0) {
        return Err(AssetError::Unsupported {
            file: name.into(),
            detail: format!("unit scale must be a positive number, got {unit_scale}"),
        });
    }
    std::str::from_utf8(bytes).map_err(|e| AssetError::Bvh {
        file: name.into(),
        line: bytes[..e.valid_up_to()]
            .iter()
            .filter(|&&b| b == b'\n')
            .count()
            + 1,
        detail: "file is not UTF-8 text".into(),
    })
}

/// Every joint of every ROOT, parents first.
fn parse_hierarchy(tok: &mut Tokens<'_>) -> Result<Vec<Joint>, AssetError> {
    tok.expect("HIERARCHY")?;
    let mut joints: Vec<Joint> = Vec::new();
    tok.expect("ROOT")?;
    parse_joint(tok, &mut joints, NO_PARENT, false, 0)?;
    while tok.peek().is_some_and(|t| t.eq_ignore_ascii_case("ROOT")) {
        tok.next("ROOT")?;
        parse_joint(tok, &mut joints, NO_PARENT, false, 0)?;
    }
    Ok(joints)
}

/// The MOTION block: a whole frame count under the key cap, a frame time in (0, 60] seconds,
/// exactly `frames × channels` values (capped before they are read), then the end of file.
fn parse_motion(
    tok: &mut Tokens<'_>,
    joints: &[Joint],
    limits: &Limits,
) -> Result<Motion, AssetError> {
    tok.expect("MOTION")?;
    tok.expect("Frames:")?;
    let frames = tok.number("frame count")?;
    if frames < 0.0 || frames.fract() != 0.0 {
        return Err(tok.err("frame count must be a whole number"));
    }
    if frames > limits.max_keys as f64 {
        return Err(AssetError::TooLarge {
            file: tok.file.into(),
            what: "frame count",
            limit: limits.max_keys,
            got: frames as u64,
        });
    }
    let frames = frames as usize;
    tok.expect("Frame")?;
    tok.expect("Time:")?;
    let frame_time = tok.number("frame time")?;
    if frame_time <= 0.0 || frame_time > 60.0 {
        return Err(tok.err(format!(
            "frame time must be in (0, 60] seconds, got {frame_time}"
        )));
    }
    let channel_count: usize = joints.iter().map(|j| j.channels.len()).sum();
    let total = frames as u64 * channel_count as u64;
    if total * 8 > limits.max_decoded_bytes {
        return Err(AssetError::TooLarge {
            file: tok.file.into(),
            what: "motion values",
            limit: limits.max_decoded_bytes / 8,
            got: total,
        });
    }
    let mut values = Vec::with_capacity(total as usize);
    for _ in 0..total {
        values.push(tok.number("a motion channel value")?);
    }
    if let Some(extra) = tok.peek() {
        tok.next("")?;
        return Err(tok.err(format!(
            "unexpected `{}` after {frames} frames of {channel_count} channels",
            clip_str(extra)
        )));
    }
    Ok(Motion {
        frames,
        frame_time,
        values,
    })
}

/// One JOINT (or End Site, or ROOT) and, recursively, its children, pushed parents first.
fn parse_joint(
    tok: &mut Tokens<'_>,
    joints: &mut Vec<Joint>,
    parent: u16,
    end_site: bool,
    depth: usize,
) -> Result<(), AssetError> {
    if depth >= MAX_DEPTH {
        return Err(AssetError::TooLarge {
            file: tok.file.into(),
            what: "joint nesting depth",
            limit: MAX_DEPTH as u64,
            got: depth as u64 + 1,
        });
    }
    let name = if end_site {
        tok.expect("Site")?;
        let p = &joints[parent as usize].name;
        format!("{p}_EndSite")
    } else {
        tok.next("joint name")?.to_string()
    };
    if joints.len() >= MAX_JOINTS {
        return Err(AssetError::TooLarge {
            file: tok.file.into(),
            what: "joint count",
            limit: MAX_JOINTS as u64,
            got: joints.len() as u64 + 1,
        });
    }
    tok.expect("{")?;
    tok.expect("OFFSET")?;
    let offset = DVec3::new(
        tok.number("offset x")?,
        tok.number("offset y")?,
        tok.number("offset z")?,
    );
    let index = joints.len() as u16;
    joints.push(Joint {
        name,
        parent,
        offset,
        channels: Vec::new(),
        end_site,
    });
    loop {
        let t = tok.next("CHANNELS, JOINT, End Site or }")?;
        match t {
            "}" => return Ok(()),
            _ if t.eq_ignore_ascii_case("CHANNELS") && !end_site => {
                if !joints[index as usize].channels.is_empty() {
                    return Err(tok.err("a joint has two CHANNELS lines"));
                }
                joints[index as usize].channels = parse_channels(tok)?;
            }
            _ if t.eq_ignore_ascii_case("JOINT") && !end_site => {
                parse_joint(tok, joints, index, false, depth + 1)?;
            }
            _ if t.eq_ignore_ascii_case("End") && !end_site => {
                parse_joint(tok, joints, index, true, depth + 1)?;
            }
            other => {
                return Err(tok.err(format!(
                    "expected CHANNELS, JOINT, End Site or }}, found `{}`",
                    clip_str(other)
                )));
            }
        }
    }
}

/// A CHANNELS line after its keyword: a count of 0 to 6, then that many distinct channel
/// names.
fn parse_channels(tok: &mut Tokens<'_>) -> Result<Vec<Channel>, AssetError> {
    let n = tok.number("channel count")?;
    if !(0.0..=6.0).contains(&n) || n.fract() != 0.0 {
        return Err(tok.err(format!("channel count must be 0 to 6, got {n}")));
    }
    let mut channels = Vec::with_capacity(n as usize);
    for _ in 0..n as usize {
        let c = tok.next("channel name")?;
        let ch = match c.to_ascii_lowercase().as_str() {
            "xposition" => Channel::Pos(0),
            "yposition" => Channel::Pos(1),
            "zposition" => Channel::Pos(2),
            "xrotation" => Channel::Rot(0),
            "yrotation" => Channel::Rot(1),
            "zrotation" => Channel::Rot(2),
            _ => return Err(tok.err(format!("unknown channel `{}`", clip_str(c)))),
        };
        if channels.contains(&ch) {
            return Err(tok.err(format!("channel `{c}` listed twice")));
        }
        channels.push(ch);
    }
    Ok(channels)
}

/// The asset: the skeleton at its OFFSETs, and one clip named after the file's stem.
fn build(name: &str, joints: &[Joint], motion: &Motion, scale: f64) -> Result<Asset, AssetError> {
    let anim = |source| AssetError::Anim {
        file: name.into(),
        source,
    };
    let skeleton = rest_skeleton(joints, scale).map_err(anim)?;
    let stem = std::path::Path::new(name)
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or(name)
        .to_string();
    let clip = clip(stem, joints, motion, scale, skeleton.joint_count()).map_err(anim)?;
    Ok(Asset {
        name: name.to_string(),
        format: AssetFormat::Bvh,
        source_index: (0..joints.len()).collect(),
        end_site: joints.iter().map(|j| j.end_site).collect(),
        skeleton,
        skins: vec![],
        meshes: vec![],
        clips: vec![clip],
        unit_scale: scale as f32,
        morph_target_names: vec![],
        materials: Vec::new(),
        images: Vec::new(),
    })
}

/// The skeleton whose rest pose puts each joint at its OFFSET (no rotation).
fn rest_skeleton(joints: &[Joint], scale: f64) -> Result<Skeleton, AnimError> {
    let rest: Vec<Transform> = joints
        .iter()
        .map(|j| Transform {
            translation: (j.offset * scale).as_vec3(),
            ..Transform::IDENTITY
        })
        .collect();
    Skeleton::new(
        joints.iter().map(|j| j.name.clone()).collect(),
        joints.iter().map(|j| j.parent).collect(),
        rest,
    )
}

/// The clip: a linear translation track for every joint with position channels and a
/// rotation track for every joint with rotation channels, one key per frame.
fn clip(
    stem: String,
    joints: &[Joint],
    motion: &Motion,
    scale: f64,
    joint_count: usize,
) -> Result<Clip, AnimError> {
    let stride: usize = joints.iter().map(|j| j.channels.len()).sum();
    let times: Vec<f32> = (0..motion.frames)
        .map(|f| (f as f64 * motion.frame_time) as f32)
        .collect();
    let mut translations = Vec::new();
    let mut rotations = Vec::new();
    let mut base = 0;
    for (index, j) in joints.iter().enumerate() {
        // Frame f's values of this joint's channels.
        let frame = |f: usize| &motion.values[f * stride + base..][..j.channels.len()];
        let has_pos = j.channels.iter().any(|c| matches!(c, Channel::Pos(_)));
        let has_rot = j.channels.iter().any(|c| matches!(c, Channel::Rot(_)));
        if motion.frames > 0 && has_pos {
            let values = (0..motion.frames)
                .map(|f| position(j, frame(f), scale))
                .collect();
            let label = format!("translation of {}", j.name);
            let track = Track::new(
                index as u16,
                Interpolation::Linear,
                times.clone(),
                values,
                1,
                &label,
            )?;
            translations.push(track);
        }
        if motion.frames > 0 && has_rot {
            let values = (0..motion.frames).map(|f| rotation(j, frame(f))).collect();
            let label = format!("rotation of {}", j.name);
            let track = Track::new(
                index as u16,
                Interpolation::Linear,
                times.clone(),
                values,
                1,
                &label,
            )?;
            rotations.push(track);
        }
        base += j.channels.len();
    }
    Clip::new(
        stem,
        translations,
        rotations,
        vec![],
        vec![],
        joint_count,
        0,
    )
}

/// A joint's translation in one frame: its OFFSET with the axes its position channels name
/// replaced by their values.
fn position(j: &Joint, values: &[f64], scale: f64) -> Vec3 {
    let mut p = j.offset;
    for (c, v) in j.channels.iter().zip(values) {
        if let Channel::Pos(axis) = c {
            p[*axis] = *v;
        }
    }
    (p * scale).as_vec3()
}

/// A joint's rotation in one frame: its rotation channels (degrees) composed intrinsically
/// in the order listed, in f64, normalised, then rounded to f32.
fn rotation(j: &Joint, values: &[f64]) -> Quat {
    let mut q = DQuat::IDENTITY;
    for (c, v) in j.channels.iter().zip(values) {
        if let Channel::Rot(axis) = c {
            let a = v.to_radians();
            q *= match axis {
                0 => DQuat::from_rotation_x(a),
                1 => DQuat::from_rotation_y(a),
                _ => DQuat::from_rotation_z(a),
            };
        }
    }
    let q = q.normalize();
    Quat::from_xyzw(q.x as f32, q.y as f32, q.z as f32, q.w as f32)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rigstream_anim::glam::Vec3;

    const TINY: &str = "HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition Yrotation Xrotation Zrotation\n JOINT Leg\n {\n  OFFSET 0 -10 0\n  CHANNELS 3 Xrotation Yrotation Zrotation\n  End Site\n  {\n   OFFSET 0 -10 0\n  }\n }\n}\nMOTION\nFrames: 2\nFrame Time: 0.5\n1 2 3 0 0 0 0 0 0\n1 2 3 90 0 0 45 0 0\n";

    fn import(text: &str) -> Result<Asset, AssetError> {
        import_bvh("tiny.bvh", text.as_bytes(), 0.01, &Limits::default())
    }

    #[test]
    fn parses_hierarchy_end_sites_and_channel_orders() {
        let a = import(TINY).unwrap();
        assert_eq!(a.skeleton.names(), &["Hips", "Leg", "Leg_EndSite"]);
        assert_eq!(a.skeleton.parents(), &[NO_PARENT, 0, 1]);
        assert_eq!(a.end_site, vec![false, false, true]);
        assert!((a.skeleton.rest_pose()[1].translation.y + 0.1).abs() < 1e-7);
        let clip = &a.clips[0];
        assert_eq!(clip.name, "tiny");
        assert!((clip.duration() - 0.5).abs() < 1e-7);
        let root_t = clip.translations()[0].values()[1];
        assert!((root_t - Vec3::new(0.01, 0.02, 0.03)).length() < 1e-7);
        // Second frame root: Yrotation 90 first, so intrinsic Ry(90)·Rx(0)·Rz(0).
        let r = clip.rotations()[0].values()[1];
        assert!(r.angle_between(Quat::from_rotation_y(std::f32::consts::FRAC_PI_2)) < 1e-6);
    }

    #[test]
    fn malformed_files_name_the_line() {
        let cases = [
            (
                TINY.replace("OFFSET 0 -10 0\n  CHANNELS", "OFFSET 0 nan 0\n  CHANNELS"),
                8,
            ),
            (
                TINY.replace(
                    "Xrotation Yrotation Zrotation",
                    "Xrotation Qrotation Zrotation",
                ),
                9,
            ),
            (TINY.replace("Frames: 2", "Frames: -2"), 17),
            (TINY.replace("1 2 3 90 0 0 45 0 0\n", "1 2 3\n"), 20),
            (TINY.replace("}\nMOTION", "MOTION"), 15),
        ];
        for (text, line) in cases {
            match import(&text) {
                Err(AssetError::Bvh { line: l, .. }) => assert_eq!(l, line, "{text}"),
                other => panic!("expected a BVH error, got {other:?}"),
            }
        }
    }

    #[test]
    fn huge_counts_are_refused_without_allocating() {
        let text = TINY.replace("Frames: 2", "Frames: 99999999999");
        assert!(matches!(import(&text), Err(AssetError::TooLarge { .. })));
        let deep: String = "HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\n".to_string()
            + &"JOINT b\n{\nOFFSET 0 0 0\n".repeat(2000);
        assert!(matches!(import(&deep), Err(AssetError::TooLarge { .. })));
    }

    #[test]
    fn truncated_everywhere_never_panics() {
        for cut in 0..TINY.len() {
            let _ = import(&TINY[..cut]);
        }
    }
}
