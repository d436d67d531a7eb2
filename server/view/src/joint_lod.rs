//! Joint levels of detail per asset ([`JointLod`], built by [`JointLodBuilder`]): from the
//! skeleton and its clips, how far each joint's subtree moves from where the rest pose would
//! put it, and for each tier the joints to keep and the rate divisor its motion allows.
//!
//! Error is the codec's metric (`docs/wire-format.md` § 4): each joint's position and three
//! virtual vertices 3 cm along its axes, in model space scaled to metres. A dropped joint is
//! filled with its rest transform (what the wire says of joints a layout leaves out), so
//! dropping joint `j` moves `j` and everything below it to where the rest pose puts them
//! under `j`'s animated parent. Disjoint dropped subtrees do not add: each vertex moves with
//! its own subtree only. So a tier keeps every joint whose subtree's *fill error* is above
//! [`FILL_SHARE`] of the tier's bound and drops the rest with their subtrees: leaf chains
//! (fingers, toes, face, tails) go first because they move least. The kept sets are closed
//! under ancestors, as the codec's joint subsets must be.
//!
//! The rest of the bound is for what interpolation adds below 60 Hz (clients lerp
//! translations and scales and nlerp rotations between received frames): each tier's rate
//! divisor is the slowest in [`RATE_DIVISORS`] (up to the tier's maximum) whose displayed
//! error, fill and interpolation together, measured over the clips, stays within the bound
//! less the codec profile's own.

use rigstream_anim::glam::{Affine3A, Vec3, Vec3A};
use rigstream_anim::{
    Clip, NO_PARENT, SamplingCursor, Skeleton, Transform, lerp_quat, local_to_model, sample_clip,
};

use crate::ViewError;
use crate::tier::{RATE_DIVISORS, TIER_COUNT, Tier, TierTable};

/// The share of a tier's error bound the rest fill of dropped joints may take; the rest is
/// left to interpolation and the codec.
pub const FILL_SHARE: f32 = 0.5;

/// The codec metric's virtual vertices: this far along each joint axis, in metres.
pub const VIRTUAL_VERTEX_M: f32 = 0.03;

/// The joints one tier keeps, and what it costs in error.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LodSet {
    /// Kept joints, sorted skeleton indices, closed under ancestors.
    pub joints: Vec<u16>,
    /// The tier's error bound in metres (tier 0: the codec profile's).
    pub bound_m: f32,
    /// The largest error the rest fill of the dropped joints makes over the clips.
    pub fill_error_m: f32,
    /// The rate divisor the tier sends this asset at.
    pub rate_divisor: u8,
    /// The largest displayed error at that divisor (fill and interpolation), over the clips.
    pub display_error_m: f32,
}

/// One asset's levels of detail, a [`LodSet`] per tier.
#[derive(Debug, Clone, PartialEq)]
pub struct JointLod {
    /// The bounding sphere of one pose (the largest over the clips): its centre in model
    /// metres, where the poses are on average ...
    pub centre_m: Vec3,
    /// ... and its radius (at least 1 cm): the sphere the grid and significance use.
    pub radius_m: f32,
    /// Per joint, the fill error of dropping its subtree (the largest over the clips).
    pub subtree_motion_m: Vec<f32>,
    /// Per tier, finest first.
    pub sets: [LodSet; TIER_COUNT],
}

impl JointLod {
    /// The set of `tier` (`None` for off).
    pub fn set(&self, tier: Tier) -> Option<&LodSet> {
        self.sets.get(tier.index())
    }
}

/// Builds a [`JointLod`]: `JointLodBuilder::new(&skeleton, &clips).scale(0.01).build(&table)`.
#[derive(Debug, Clone)]
#[must_use]
pub struct JointLodBuilder<'a> {
    skeleton: &'a Skeleton,
    clips: &'a [Clip],
    scale: f32,
    sample_hz: f32,
    codec_bound_m: f32,
    overrides: [Option<Vec<String>>; TIER_COUNT],
}

/// The sampled motion and the scratch the stages share.
struct Motion<'a> {
    skeleton: &'a Skeleton,
    root: Affine3A,
    /// Per clip, per frame: local transforms.
    locals: Vec<Vec<Vec<Transform>>>,
    /// Per clip, per frame: exact model transforms (scaled).
    models: Vec<Vec<Vec<Affine3A>>>,
    /// Rest transforms as matrices.
    rest: Vec<Affine3A>,
    /// Per joint: itself and its descendants, parents first.
    subtrees: Vec<Vec<u16>>,
}

impl<'a> JointLodBuilder<'a> {
    /// Levels of detail of `skeleton` over `clips` (an asset with no clips keeps every
    /// joint), at scale 1, sampled at 60 Hz, against the preview profile's 1 mm.
    pub fn new(skeleton: &'a Skeleton, clips: &'a [Clip]) -> Self {
        Self {
            skeleton,
            clips,
            scale: 1.0,
            sample_hz: 60.0,
            codec_bound_m: 0.001,
            overrides: Default::default(),
        }
    }

    /// Metres per model unit (the asset's scale in the scene).
    pub fn scale(mut self, scale: f32) -> Self {
        self.scale = scale;
        self
    }

    /// The tick rate the clips are sampled at (and divisors count in).
    pub fn sample_hz(mut self, hz: f32) -> Self {
        self.sample_hz = hz;
        self
    }

    /// The codec profile's own error bound, in metres.
    pub fn codec_bound_m(mut self, bound: f32) -> Self {
        self.codec_bound_m = bound;
        self
    }

    /// The asset's own joint set for `tier` (joint names; closed under ancestors when
    /// built). Its fill error is measured and reported, not held to the bound.
    pub fn lod_set(mut self, tier: Tier, joints: Vec<String>) -> Self {
        if let Some(slot) = self.overrides.get_mut(tier.index()) {
            *slot = Some(joints);
        }
        self
    }

    /// Samples the clips, measures each subtree's fill error, picks each tier's set and
    /// divisor.
    ///
    /// # Errors
    /// [`ViewError::BadSetting`] for a non-finite or non-positive scale, rate or bound or a
    /// bad table, [`ViewError::UnknownJoint`] for an override naming a joint the skeleton
    /// lacks, [`ViewError::Clip`] for a clip of another skeleton.
    pub fn build(&self, table: &TierTable) -> Result<JointLod, ViewError> {
        self.check(table)?;
        // Stage 1: the clips sampled at the tick rate, exact model poses.
        let motion = Motion::sample(self.skeleton, self.clips, self.scale, self.sample_hz)?;
        // Stage 2: the bounding sphere the tiers' bounds scale with.
        let (centre_m, radius_m) = motion.sphere();
        // Stage 3: every subtree's fill error.
        let subtree_motion_m = motion.subtree_fill_errors();
        // Stage 4: per tier, the kept set, then the slowest divisor within the bound.
        let mut sets: [LodSet; TIER_COUNT] = Default::default();
        for (i, set) in sets.iter_mut().enumerate() {
            let tier = Tier::new(i).unwrap_or(Tier::OFF);
            let bound_m = table
                .error_bound_m(tier, radius_m)
                .unwrap_or(self.codec_bound_m)
                .max(self.codec_bound_m);
            let keep = match &self.overrides[i] {
                Some(names) => self.named_set(i, names)?,
                None if tier == Tier::FULL => vec![true; self.skeleton.joint_count()],
                None => motion.keep_above(&subtree_motion_m, bound_m * FILL_SHARE),
            };
            let fill_error_m = motion.display_error(&keep, 1);
            let mut rate_divisor = 1;
            let mut display_error_m = fill_error_m;
            for &d in RATE_DIVISORS.iter().filter(|&&d| d > 1) {
                if d > table.max_rate_divisor(tier) {
                    break;
                }
                let e = motion.display_error(&keep, usize::from(d));
                if e + self.codec_bound_m > bound_m {
                    break;
                }
                (rate_divisor, display_error_m) = (d, e);
            }
            *set = LodSet {
                joints: (0..keep.len())
                    .filter(|&j| keep[j])
                    .map(|j| j as u16)
                    .collect(),
                bound_m,
                fill_error_m,
                rate_divisor,
                display_error_m,
            };
        }
        Ok(JointLod {
            centre_m,
            radius_m,
            subtree_motion_m,
            sets,
        })
    }

    /// The settings, before any sampling.
    fn check(&self, table: &TierTable) -> Result<(), ViewError> {
        table.validate()?;
        for (field, v) in [
            ("joint_lod.scale", self.scale),
            ("joint_lod.sample_hz", self.sample_hz),
            ("joint_lod.codec_bound_m", self.codec_bound_m),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(ViewError::BadSetting {
                    field: field.into(),
                    why: format!("{v} is not usable; use a finite value above 0"),
                });
            }
        }
        Ok(())
    }

    /// An override's names as a keep mask, closed under ancestors.
    fn named_set(&self, tier: usize, names: &[String]) -> Result<Vec<bool>, ViewError> {
        let mut keep = vec![false; self.skeleton.joint_count()];
        for name in names {
            let mut j = self
                .skeleton
                .find(name)
                .ok_or_else(|| ViewError::UnknownJoint {
                    tier,
                    name: name.clone(),
                })?;
            loop {
                keep[j] = true;
                match self.skeleton.parent(j) {
                    Some(p) => j = p,
                    None => break,
                }
            }
        }
        Ok(keep)
    }
}

impl<'a> Motion<'a> {
    /// Every clip sampled at `hz` from 0 to its duration (the last frame at the end).
    fn sample(
        skeleton: &'a Skeleton,
        clips: &[Clip],
        scale: f32,
        hz: f32,
    ) -> Result<Self, ViewError> {
        let n = skeleton.joint_count();
        let root = Affine3A::from_scale(Vec3::splat(scale));
        let mut locals = Vec::with_capacity(clips.len());
        let mut models = Vec::with_capacity(clips.len());
        let mut morph = vec![0.0; skeleton.morph_weight_count()];
        for (ci, clip) in clips.iter().enumerate() {
            let frames = (clip.duration() * hz).floor() as usize + 1;
            let mut cursor = SamplingCursor::new(clip);
            let (mut ls, mut ms) = (Vec::with_capacity(frames), Vec::with_capacity(frames));
            for f in 0..frames {
                let t = (f as f32 / hz).min(clip.duration());
                let mut pose = skeleton.rest_pose().to_vec();
                let mut model = vec![Affine3A::IDENTITY; n];
                sample_clip(clip, skeleton, t, &mut cursor, &mut pose, &mut morph)
                    .and_then(|()| local_to_model(skeleton, &pose, &root, &mut model))
                    .map_err(|source| ViewError::Clip { clip: ci, source })?;
                ls.push(pose);
                ms.push(model);
            }
            locals.push(ls);
            models.push(ms);
        }
        let mut subtrees: Vec<Vec<u16>> = (0..n).map(|j| vec![j as u16]).collect();
        for k in 0..n {
            let mut a = skeleton.parent(k);
            while let Some(p) = a {
                subtrees[p].push(k as u16);
                a = skeleton.parent(p);
            }
        }
        Ok(Self {
            skeleton,
            root,
            locals,
            models,
            rest: skeleton
                .rest_pose()
                .iter()
                .map(Transform::to_affine)
                .collect(),
            subtrees,
        })
    }

    /// Every exact pose, frame by frame (the rest pose alone for an asset with no clips).
    fn frames(&self) -> impl Iterator<Item = &Vec<Affine3A>> {
        self.models.iter().flatten()
    }

    /// The bounding sphere of one pose: the radius the largest over the frames (the rest
    /// pose's alone when there are no clips) of every joint's distance from the pose's box
    /// centre, at least 1 cm; the centre where those box centres are on average. A clip
    /// that walks away from the origin moves the character, not its sphere's size.
    fn sphere(&self) -> (Vec3, f32) {
        let mut rest = vec![Affine3A::IDENTITY; self.skeleton.joint_count()];
        let _ = local_to_model(
            self.skeleton,
            self.skeleton.rest_pose(),
            &self.root,
            &mut rest,
        );
        let (mut sum, mut count, mut radius) = (Vec3A::ZERO, 0u32, 0.01f32);
        let poses = self.frames().count();
        for pose in self.frames().chain((poses == 0).then_some(&rest)) {
            let mut lo = Vec3A::splat(f32::INFINITY);
            let mut hi = Vec3A::splat(f32::NEG_INFINITY);
            for m in pose {
                lo = lo.min(m.translation);
                hi = hi.max(m.translation);
            }
            let centre = (lo + hi) * 0.5;
            for m in pose {
                radius = radius.max(m.translation.distance(centre));
            }
            sum += centre;
            count += 1;
        }
        ((sum / count.max(1) as f32).into(), radius)
    }

    /// Per joint, the largest fill error of dropping its subtree, over every frame.
    fn subtree_fill_errors(&self) -> Vec<f32> {
        let n = self.skeleton.joint_count();
        let parents = self.skeleton.parents();
        let mut out = vec![0f32; n];
        let mut fill = vec![Affine3A::IDENTITY; n];
        for model in self.frames() {
            for (j, sub) in self.subtrees.iter().enumerate() {
                let mut worst = out[j];
                for &k in sub {
                    let k = usize::from(k);
                    let p = parents[k];
                    let base = if k == j {
                        if p == NO_PARENT {
                            self.root
                        } else {
                            model[p as usize]
                        }
                    } else {
                        fill[p as usize]
                    };
                    fill[k] = base * self.rest[k];
                    worst = worst.max(vertex_error(&fill[k], &model[k]));
                }
                out[j] = worst;
            }
        }
        out
    }

    /// The keep mask: roots always, then every joint whose subtree's fill error is above
    /// `fill_bound` while its parent is kept; the rest go with their subtrees.
    fn keep_above(&self, subtree_error: &[f32], fill_bound: f32) -> Vec<bool> {
        let n = self.skeleton.joint_count();
        let mut keep = vec![false; n];
        for j in 0..n {
            keep[j] = match self.skeleton.parent(j) {
                None => true,
                Some(p) => keep[p] && subtree_error[j] > fill_bound,
            };
        }
        keep
    }

    /// The largest error, over every frame, of what a client shows when it receives every
    /// `divisor`-th frame with the joints outside `keep` at rest and interpolates between
    /// them (lerp translation and scale, nlerp rotation), against the exact pose.
    fn display_error(&self, keep: &[bool], divisor: usize) -> f32 {
        let n = self.skeleton.joint_count();
        let rest = self.skeleton.rest_pose();
        let mut shown = vec![Transform::IDENTITY; n];
        let mut model = vec![Affine3A::IDENTITY; n];
        let mut worst = 0f32;
        for (locals, frames) in self.locals.iter().zip(&self.models) {
            let last = locals.len().saturating_sub(1);
            for (f, exact) in frames.iter().enumerate() {
                let a = f / divisor * divisor;
                let b = (a + divisor).min(last);
                let s = if b > a {
                    (f - a) as f32 / (b - a) as f32
                } else {
                    0.0
                };
                for (j, out) in shown.iter_mut().enumerate() {
                    *out = if keep[j] {
                        let (x, y) = (&locals[a][j], &locals[b][j]);
                        Transform {
                            translation: x.translation.lerp(y.translation, s),
                            rotation: lerp_quat(x.rotation, y.rotation, s),
                            scale: x.scale.lerp(y.scale, s),
                        }
                    } else {
                        rest[j]
                    };
                }
                let _ = local_to_model(self.skeleton, &shown, &self.root, &mut model);
                for (m, e) in model.iter().zip(exact) {
                    worst = worst.max(vertex_error(m, e));
                }
            }
        }
        worst
    }
}

/// The codec metric between two placements of one joint: the largest distance between its
/// origins and its three virtual vertices ([`VIRTUAL_VERTEX_M`] along each axis, whatever
/// the joint's scale).
pub fn vertex_error(a: &Affine3A, b: &Affine3A) -> f32 {
    let mut worst = a.translation.distance(b.translation);
    for (u, v) in [
        (a.matrix3.x_axis, b.matrix3.x_axis),
        (a.matrix3.y_axis, b.matrix3.y_axis),
        (a.matrix3.z_axis, b.matrix3.z_axis),
    ] {
        let pa = a.translation + u.normalize_or_zero() * VIRTUAL_VERTEX_M;
        let pb = b.translation + v.normalize_or_zero() * VIRTUAL_VERTEX_M;
        worst = worst.max(pa.distance(pb));
    }
    worst
}

#[cfg(test)]
mod tests {
    use rigstream_anim::glam::Quat;
    use rigstream_anim::{Interpolation, Track};

    use super::*;

    /// A chain of three joints 1 m apart along y; the last one swings about z by `swing`
    /// radians over one second.
    fn arm(swing: f32) -> (Skeleton, Vec<Clip>) {
        let t = |y: f32| Transform {
            translation: Vec3::new(0.0, y, 0.0),
            ..Transform::IDENTITY
        };
        let skeleton = Skeleton::new(
            vec![
                "root".into(),
                "upper".into(),
                "hand".into(),
                "finger".into(),
            ],
            vec![NO_PARENT, 0, 1, 2],
            vec![t(0.0), t(1.0), t(1.0), t(0.1)],
        )
        .unwrap();
        let track = Track::new(
            2,
            Interpolation::Linear,
            vec![0.0, 1.0],
            vec![Quat::IDENTITY, Quat::from_rotation_z(swing)],
            1,
            "hand",
        )
        .unwrap();
        let clip = Clip::new("swing".into(), vec![], vec![track], vec![], vec![], 4, 0).unwrap();
        (skeleton, vec![clip])
    }

    #[test]
    fn a_still_leaf_is_dropped_and_a_moving_one_kept_by_its_bound() {
        let (skeleton, clips) = arm(0.2);
        let table = TierTable::standard();
        let lod = JointLodBuilder::new(&skeleton, &clips)
            .build(&table)
            .unwrap();
        // The hand's subtree (hand and finger) moves: 0.1 m finger at 0.2 rad.
        assert!(
            lod.subtree_motion_m[2] > 0.015,
            "{:?}",
            lod.subtree_motion_m
        );
        // The finger alone never moves against its parent.
        assert!(lod.subtree_motion_m[3] < 1e-6);
        assert_eq!(lod.sets[0].joints, vec![0, 1, 2, 3]);
        for set in &lod.sets[1..] {
            assert!(!set.joints.contains(&3));
            assert!(set.fill_error_m <= set.bound_m * FILL_SHARE + 1e-6);
            assert!(set.display_error_m + 0.001 <= set.bound_m + 1e-6);
        }
    }

    #[test]
    fn overrides_are_closed_under_ancestors_and_unknown_names_refused() {
        let (skeleton, clips) = arm(0.2);
        let table = TierTable::standard();
        let lod = JointLodBuilder::new(&skeleton, &clips)
            .lod_set(Tier::COARSEST, vec!["hand".into()])
            .build(&table)
            .unwrap();
        assert_eq!(lod.sets[3].joints, vec![0, 1, 2]);
        let err = JointLodBuilder::new(&skeleton, &clips)
            .lod_set(Tier::new(1).unwrap(), vec!["tail".into()])
            .build(&table)
            .unwrap_err();
        assert_eq!(
            err.to_string(),
            "lod_sets[1] names joint \"tail\", which the skeleton lacks; use the skeleton's joint names"
        );
        let err = JointLodBuilder::new(&skeleton, &clips)
            .scale(0.0)
            .build(&table)
            .unwrap_err();
        assert!(err.to_string().starts_with("joint_lod.scale"));
    }

    #[test]
    fn a_fast_motion_asks_for_a_faster_rate() {
        let table = TierTable::standard();
        let (skeleton, slow) = arm(0.05);
        let (_, fast) = arm(3.0);
        let slow = JointLodBuilder::new(&skeleton, &slow)
            .build(&table)
            .unwrap();
        let fast = JointLodBuilder::new(&skeleton, &fast)
            .build(&table)
            .unwrap();
        assert!(slow.sets[3].rate_divisor >= fast.sets[3].rate_divisor);
        for set in &fast.sets {
            assert!(set.display_error_m + 0.001 <= set.bound_m + 1e-6 || set.rate_divisor == 1);
        }
    }
}
