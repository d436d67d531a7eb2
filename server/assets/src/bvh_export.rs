//! BVH export: a skeleton and one local pose per frame written as a BVH file that
//! [`crate::import_bvh`] reads back to the same poses. Every joint's rotation goes in
//! `Zrotation Xrotation Yrotation` channels (degrees, composed intrinsically in that order,
//! as the importer composes them), roots and any joint whose translation moves get position
//! channels, joints flagged as End Sites become `End Site` blocks, and lengths are divided by
//! `unit_scale` (metres per file unit) so that importing with the same `unit_scale` gives
//! the same metres. Scale is not written: BVH has no scale channel.

use std::fmt::Write;

#[cfg(test)]
use rigstream_anim::glam::DQuat;
use rigstream_anim::glam::{EulerRot, Vec3};
use rigstream_anim::{Skeleton, Transform};

use crate::AssetError;

/// What [`export_bvh`] writes.
#[derive(Debug, Clone, Copy)]
pub struct BvhExport<'a> {
    /// The skeleton (joint names become BVH names).
    pub skeleton: &'a Skeleton,
    /// Per joint, whether it is an End Site (a leaf written as `End Site`).
    pub end_site: &'a [bool],
    /// Frame-major local poses, one transform per joint.
    pub frames: &'a [Vec<Transform>],
    /// Seconds between frames.
    pub frame_time: f64,
    /// Metres per file unit.
    pub unit_scale: f32,
}

/// The BVH text of `e`.
///
/// # Errors
/// [`AssetError::Export`] for no frames, a pose of the wrong length, a non-positive frame
/// time or unit scale, or a joint name BVH cannot hold (empty or with whitespace).
pub fn export_bvh(e: &BvhExport<'_>) -> Result<String, AssetError> {
    let sk = e.skeleton;
    let n = sk.joint_count();
    let bad = |reason: String| {
        Err(AssetError::Export {
            format: "BVH",
            reason,
        })
    };
    if e.frames.is_empty() {
        return bad("there are no frames to write".into());
    }
    if let Some(f) = e.frames.iter().position(|p| p.len() != n) {
        return bad(format!(
            "frame {f} has {} transforms for {n} joints",
            e.frames[f].len()
        ));
    }
    let positive = |v: f64| v.is_finite() && v > 0.0;
    if !(positive(e.frame_time) && positive(e.unit_scale as f64)) {
        return bad(format!(
            "frame time {} and unit scale {} must be above 0",
            e.frame_time, e.unit_scale
        ));
    }
    if let Some(name) = sk
        .names()
        .iter()
        .find(|s| s.is_empty() || s.contains(char::is_whitespace))
    {
        return bad(format!("joint name {name:?} is empty or has whitespace"));
    }
    let end = |j: usize| e.end_site.get(j).copied().unwrap_or(false) && children(sk, j).is_empty();
    let positions: Vec<bool> = (0..n)
        .map(|j| {
            !end(j)
                && (sk.parent(j).is_none()
                    || e.frames
                        .iter()
                        .any(|p| p[j].translation != sk.rest_pose()[j].translation))
        })
        .collect();
    let mut out = String::from("HIERARCHY\n");
    let mut order = Vec::new();
    for root in (0..n).filter(|&j| sk.parent(j).is_none()) {
        write_joint(&mut out, e, root, 0, &positions, &end, &mut order);
    }
    let _ = write!(
        out,
        "MOTION\nFrames: {}\nFrame Time: {}\n",
        e.frames.len(),
        e.frame_time
    );
    let unit = e.unit_scale as f64;
    for pose in e.frames {
        let mut line = Vec::with_capacity(order.len() * 6);
        for &j in &order {
            let t: &Transform = &pose[j];
            if positions[j] {
                line.extend(t.translation.as_dvec3().to_array().map(|v| v / unit));
            }
            let (z, x, y) = t.rotation.as_dquat().normalize().to_euler(EulerRot::ZXY);
            line.extend([z, x, y].map(f64::to_degrees));
        }
        let text: Vec<String> = line.iter().map(|v| format!("{v}")).collect();
        out.push_str(&text.join(" "));
        out.push('\n');
    }
    Ok(out)
}

fn children(sk: &Skeleton, j: usize) -> Vec<usize> {
    (0..sk.joint_count())
        .filter(|&c| sk.parent(c) == Some(j))
        .collect()
}

/// One joint's block and its children's, depth first; `order` gets the joints with channels.
fn write_joint(
    out: &mut String,
    e: &BvhExport<'_>,
    j: usize,
    depth: usize,
    positions: &[bool],
    end: &dyn Fn(usize) -> bool,
    order: &mut Vec<usize>,
) {
    let sk = e.skeleton;
    let pad = "  ".repeat(depth);
    let offset: Vec3 = sk.rest_pose()[j].translation / e.unit_scale;
    let offset = format!(
        "{pad}  OFFSET {} {} {}\n",
        offset.x as f64, offset.y as f64, offset.z as f64
    );
    if end(j) {
        let _ = write!(out, "{pad}End Site\n{pad}{{\n{offset}{pad}}}\n");
        return;
    }
    let head = if sk.parent(j).is_none() {
        "ROOT"
    } else {
        "JOINT"
    };
    let _ = write!(out, "{pad}{head} {}\n{pad}{{\n{offset}", sk.names()[j]);
    let channels = if positions[j] {
        "CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation"
    } else {
        "CHANNELS 3 Zrotation Xrotation Yrotation"
    };
    let _ = writeln!(out, "{pad}  {channels}");
    order.push(j);
    for c in children(sk, j) {
        write_joint(out, e, c, depth + 1, positions, end, order);
    }
    let _ = writeln!(out, "{pad}}}");
}

/// `q` as the importer reads back `Zrotation Xrotation Yrotation` degrees (for tests).
#[cfg(test)]
fn reread(q: DQuat) -> DQuat {
    let (z, x, y) = q.to_euler(EulerRot::ZXY);
    DQuat::from_rotation_z(z) * DQuat::from_rotation_x(x) * DQuat::from_rotation_y(y)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Limits, import_bvh, import_file};
    use rigstream_anim::glam::Affine3A;
    use rigstream_anim::{SamplingCursor, local_to_model, sample_clip};

    #[test]
    fn zxy_euler_angles_compose_back_to_the_rotation() {
        let q = DQuat::from_euler(EulerRot::XYZ, 0.3, -1.2, 2.5);
        assert!(
            reread(q).angle_between(q) < 1e-7,
            "{}",
            reread(q).angle_between(q)
        );
    }

    #[test]
    fn the_cmu_walk_reimports_to_the_same_poses() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../assets/cmu_02_01_walk.bvh");
        let a = import_file(&path, 0.056444, &Limits::default()).unwrap();
        let sk = &a.skeleton;
        let clip = &a.clips[0];
        let rate = 120.0;
        let frames: Vec<Vec<Transform>> = (0..200)
            .map(|f| {
                let mut pose = sk.rest_pose().to_vec();
                let mut cursor = SamplingCursor::new(clip);
                sample_clip(
                    clip,
                    sk,
                    f as f32 / rate,
                    &mut cursor,
                    &mut pose,
                    &mut Vec::new(),
                )
                .unwrap();
                pose
            })
            .collect();
        let text = export_bvh(&BvhExport {
            skeleton: sk,
            end_site: &a.end_site,
            frames: &frames,
            frame_time: 1.0 / rate as f64,
            unit_scale: 0.056444,
        })
        .unwrap();
        let b = import_bvh("again.bvh", text.as_bytes(), 0.056444, &Limits::default()).unwrap();
        assert_eq!(b.skeleton.names(), sk.names());
        assert_eq!(b.end_site, a.end_site);
        let mut worst = 0.0f32;
        let (mut ma, mut mb) = (
            vec![Affine3A::IDENTITY; sk.joint_count()],
            vec![Affine3A::IDENTITY; sk.joint_count()],
        );
        for (f, pose) in frames.iter().enumerate() {
            let mut back = b.skeleton.rest_pose().to_vec();
            let mut cursor = SamplingCursor::new(&b.clips[0]);
            sample_clip(
                &b.clips[0],
                &b.skeleton,
                f as f32 / rate,
                &mut cursor,
                &mut back,
                &mut Vec::new(),
            )
            .unwrap();
            local_to_model(sk, pose, &Affine3A::IDENTITY, &mut ma).unwrap();
            local_to_model(&b.skeleton, &back, &Affine3A::IDENTITY, &mut mb).unwrap();
            for (x, y) in ma.iter().zip(&mb) {
                worst = worst.max(Vec3::from(x.translation).distance(Vec3::from(y.translation)));
            }
        }
        // 1e-4 of a 1.7 m figure.
        assert!(worst < 1.7e-4, "worst joint {worst} m apart");
    }
}
