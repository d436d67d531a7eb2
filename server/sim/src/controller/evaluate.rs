//! [`Controller::evaluate`]: the pose of a controller's current state. Layer by layer, each
//! entry's clip or blend space is sampled, the entries are blended by their fade weights, and
//! the layer goes over the layers below it by weight and mask (override) or is added
//! (additive); morph weights follow the same path, then the commanded overrides.

use rigstream_anim::{
    BlendLayer, PoseSoa, SamplingCursor, Transform, apply_additive, blend_poses, lerp_quat,
    lerp_soa, make_additive, sample_clip_masked, sample_clip_soa,
};

use super::{Controller, Cursors, EvalScratch, Layer, Source};
use crate::SimError;
use crate::blend_space::BlendSpace;
use crate::character_asset::{CharacterAsset, LayerKind, hold_in_place};
use crate::ramp::Ramp;

impl Controller {
    /// Evaluates the pose: every layer's clips sampled and blended, layers combined by weight
    /// and mask (override) or added (additive), morph weights from the clips then the
    /// overrides. Root joints are held in place when the asset extracts root motion.
    ///
    /// # Errors
    /// [`SimError::Anim`] when buffers do not fit the skeleton.
    pub fn evaluate(
        &self,
        asset: &CharacterAsset,
        s: &mut EvalScratch,
        pose: &mut [Transform],
        morph: &mut [f32],
    ) -> Result<(), SimError> {
        reset_to_rest(asset, pose, morph);
        s.fit(asset);
        for (li, l) in self.layers.iter().enumerate() {
            let lw = l.weight.value();
            if l.entries.is_empty() || lw <= 0.0 {
                continue;
            }
            let def = &asset.layers[li];
            let layer = LayerEval {
                asset,
                additive: def.kind == LayerKind::Additive,
                mask: def.mask.as_deref().map(|mk| mk.weights()),
            };
            // Each entry sampled into its own pose.
            sample_entries(&layer, l, s)?;
            // The layer's own pose: its entries blended by their fade weights.
            blend_entries(&layer, l.entries.len(), s)?;
            // The layer over (or added to) the layers below it.
            combine(&layer, li, lw, s, pose, morph)?;
        }
        override_morphs(&self.morph_override, morph);
        Ok(())
    }
}

/// What every stage of one layer's evaluation reads: the asset, whether the layer is
/// additive, and its mask's per-joint weights.
struct LayerEval<'a> {
    asset: &'a CharacterAsset,
    additive: bool,
    mask: Option<&'a [f32]>,
}

impl EvalScratch {
    /// The per-layer buffers sized for the asset's joints and morph weights.
    fn fit(&mut self, asset: &CharacterAsset) {
        let n = asset.skeleton.joint_count();
        let m = asset.skeleton.morph_weight_count();
        for buf in [&mut self.layer_pose, &mut self.point_pose] {
            buf.resize(n, Transform::IDENTITY);
        }
        self.layer_morph.resize(m, 0.0);
        self.point_morph.resize(m, 0.0);
        self.blend_scratch.resize(n, 0.0);
    }
}

/// The rest pose and the morph slots' default weights, under every layer.
fn reset_to_rest(asset: &CharacterAsset, pose: &mut [Transform], morph: &mut [f32]) {
    let sk = &asset.skeleton;
    pose.copy_from_slice(sk.rest_pose());
    for slot in sk.morph_slots() {
        morph[slot.offset..slot.offset + slot.defaults.len()].copy_from_slice(&slot.defaults);
    }
}

/// Entry `ei`'s pose and morph weights into `s.poses[ei]` and `s.morphs[ei]`, its fade
/// weight into `s.weights`.
fn sample_entries(layer: &LayerEval<'_>, l: &Layer, s: &mut EvalScratch) -> Result<(), SimError> {
    let asset = layer.asset;
    let n = asset.skeleton.joint_count();
    let m = asset.skeleton.morph_weight_count();
    while s.poses.len() < l.entries.len() {
        s.poses.push(vec![Transform::IDENTITY; n]);
        s.morphs.push(vec![0.0; m]);
    }
    s.weights.clear();
    for (ei, e) in l.entries.iter().enumerate() {
        s.poses[ei].resize(n, Transform::IDENTITY);
        s.morphs[ei].resize(m, 0.0);
        s.weights.push(e.weight.value());
        match &e.source {
            Source::Clip { clip, head } => {
                sample_into(
                    asset,
                    *clip,
                    head.clip_time(),
                    &mut s.cursors,
                    layer.mask,
                    &mut s.poses[ei],
                    &mut s.morphs[ei],
                )?;
                if layer.additive {
                    make_additive_in_place(
                        &mut s.poses[ei],
                        &asset.references[*clip as usize],
                        &mut s.point_pose,
                    )?;
                }
            }
            Source::Space {
                space,
                param,
                phase,
                ..
            } => sample_space(layer, *space, param, *phase, ei, s)?,
        }
    }
    Ok(())
}

/// A blend-space entry: its points' poses accumulated with the blend weights at parameter
/// `param`, each point at the same phase.
fn sample_space(
    layer: &LayerEval<'_>,
    space: u16,
    param: &[Ramp; 2],
    phase: f32,
    ei: usize,
    s: &mut EvalScratch,
) -> Result<(), SimError> {
    let asset = layer.asset;
    let bs = &asset.blend_spaces[space as usize];
    let mut w = std::mem::take(&mut s.space_weights);
    bs.weights([param[0].value(), param[1].value()], &mut w);
    let sampled = if layer.mask.is_none() && asset.skeleton.morph_weight_count() == 0 {
        // On planes (vector loops; the same bits as the per-joint lerp): no mask and no
        // morph weights to carry.
        sample_space_planes(asset, bs, &w, phase, ei, s)
    } else {
        sample_space_joints(layer, bs, &w, phase, ei, s)
    };
    s.space_weights = w;
    sampled
}

/// [`sample_space`] on planes: each point sampled into `s.plane_point` (the first into
/// `s.plane_acc`) and lerped into the sum by its share of the weight so far.
fn sample_space_planes(
    asset: &CharacterAsset,
    bs: &BlendSpace,
    w: &[f32],
    phase: f32,
    ei: usize,
    s: &mut EvalScratch,
) -> Result<(), SimError> {
    let n = asset.skeleton.joint_count();
    if s.plane_acc.joint_count() != n {
        s.plane_acc = PoseSoa::new(n);
        s.plane_point = PoseSoa::new(n);
    }
    let mut total = 0.0;
    let mut any = false;
    let used = bs.points.iter().zip(w).filter(|(_, pw)| **pw > 0.0);
    for (k, ((c, _), pw)) in used.enumerate() {
        let t = phase.fract() * asset.clips[*c as usize].duration();
        let target = if k == 0 {
            &mut s.plane_acc
        } else {
            &mut s.plane_point
        };
        sample_planes_into(asset, *c, t, &mut s.cursors, target)?;
        total += pw;
        if k > 0 {
            lerp_soa(&mut s.plane_acc, &s.plane_point, pw / total)?;
        }
        any = true;
    }
    if any {
        s.plane_acc.write_to(&mut s.poses[ei])?;
    }
    Ok(())
}

/// [`sample_space`] per joint, with the layer's mask and the morph weights: the first point
/// samples straight into the entry's pose, each later one into `s.point_pose` and is lerped
/// in by its share of the weight so far.
fn sample_space_joints(
    layer: &LayerEval<'_>,
    bs: &BlendSpace,
    w: &[f32],
    phase: f32,
    ei: usize,
    s: &mut EvalScratch,
) -> Result<(), SimError> {
    let asset = layer.asset;
    let mut total = 0.0;
    let used = bs.points.iter().zip(w).filter(|(_, pw)| **pw > 0.0);
    for (k, ((c, _), pw)) in used.enumerate() {
        let c = *c;
        let d = asset.clips[c as usize].duration();
        let (pose, morph) = if k == 0 {
            (&mut s.poses[ei], &mut s.morphs[ei])
        } else {
            (&mut s.point_pose, &mut s.point_morph)
        };
        sample_into(
            asset,
            c,
            phase.fract() * d,
            &mut s.cursors,
            layer.mask,
            pose,
            morph,
        )?;
        total += pw;
        if k > 0 {
            let a = pw / total;
            lerp_pose(&mut s.poses[ei], &s.point_pose, a, None);
            lerp_morph(&mut s.morphs[ei], &s.point_morph, a);
        }
    }
    Ok(())
}

/// The layer's entries blended by their fade weights into `s.layer_pose` and
/// `s.layer_morph` (an additive layer's missing weight is the identity, an override
/// layer's the rest pose).
fn blend_entries(
    layer: &LayerEval<'_>,
    entries: usize,
    s: &mut EvalScratch,
) -> Result<(), SimError> {
    if entries == 1 {
        // Every sample overwrites the whole pose, so swapping is as good as copying.
        std::mem::swap(&mut s.layer_pose, &mut s.poses[0]);
        std::mem::swap(&mut s.layer_morph, &mut s.morphs[0]);
        return Ok(());
    }
    let sk = &layer.asset.skeleton;
    let layers: Vec<BlendLayer<'_>> = s
        .weights
        .iter()
        .enumerate()
        .map(|(i, w)| BlendLayer {
            pose: &s.poses[i],
            weight: *w,
            mask: None,
        })
        .collect();
    let rest: &[Transform] = if layer.additive {
        &vec![Transform::IDENTITY; sk.joint_count()]
    } else {
        sk.rest_pose()
    };
    blend_poses(&layers, rest, &mut s.blend_scratch, &mut s.layer_pose)?;
    let total: f32 = s.weights.iter().sum();
    s.layer_morph.fill(0.0);
    if total > 0.0 {
        for (i, w) in s.weights.iter().enumerate() {
            for (o, v) in s.layer_morph.iter_mut().zip(&s.morphs[i]) {
                *o += v * w / total;
            }
        }
    }
    Ok(())
}

/// The layer's pose onto the pose so far: added at weight `lw` (additive), copied (a full
/// unmasked base layer), else lerped by `lw` and the mask; morph weights lerped likewise.
fn combine(
    layer: &LayerEval<'_>,
    li: usize,
    lw: f32,
    s: &EvalScratch,
    pose: &mut [Transform],
    morph: &mut [f32],
) -> Result<(), SimError> {
    if layer.additive {
        apply_additive(pose, &s.layer_pose, lw, layer.mask)?;
    } else if li == 0 && lw >= 1.0 && layer.mask.is_none() {
        pose.copy_from_slice(&s.layer_pose);
        morph.copy_from_slice(&s.layer_morph);
    } else {
        lerp_pose(pose, &s.layer_pose, lw.min(1.0), layer.mask);
        lerp_morph(morph, &s.layer_morph, lw.min(1.0));
    }
    Ok(())
}

/// Morph weights set by command replace the clips' values.
fn override_morphs(overrides: &[Option<Ramp>], morph: &mut [f32]) {
    for (o, r) in morph.iter_mut().zip(overrides) {
        if let Some(r) = r {
            *o = r.value();
        }
    }
}

/// The key cursor of `clip` of `asset`, made or replaced where it does not fit the clip.
fn cursor<'c>(
    cursors: &'c mut Cursors,
    asset: &CharacterAsset,
    clip: u16,
) -> &'c mut SamplingCursor {
    let c = &asset.clips[clip as usize];
    let key = (asset as *const CharacterAsset as usize, clip);
    // Keyed by the asset's address: an asset dropped and another allocated at the same
    // address could leave a cursor of another clip; one that does not fit is replaced (one
    // that fits is only a hint, so results never depend on it).
    let cursor = cursors.entry(key).or_insert_with(|| SamplingCursor::new(c));
    if !cursor.fits(c) {
        *cursor = SamplingCursor::new(c);
    }
    cursor
}

/// `clip` at `time` into `pose` and `morph` (joints the mask leaves at 0 untouched), the
/// root held in place where the asset extracts root motion.
fn sample_into(
    asset: &CharacterAsset,
    clip: u16,
    time: f32,
    cursors: &mut Cursors,
    mask: Option<&[f32]>,
    pose: &mut [Transform],
    morph: &mut [f32],
) -> Result<(), SimError> {
    let c = &asset.clips[clip as usize];
    let cursor = cursor(cursors, asset, clip);
    sample_clip_masked(c, &asset.skeleton, time, cursor, mask, pose, morph)?;
    if let Some(r) = asset.root_joint {
        hold_in_place(&mut pose[r as usize], asset.root_start(clip as usize));
    }
    Ok(())
}

/// [`sample_into`] on planes (no mask, no morph weights).
fn sample_planes_into(
    asset: &CharacterAsset,
    clip: u16,
    time: f32,
    cursors: &mut Cursors,
    pose: &mut PoseSoa,
) -> Result<(), SimError> {
    let c = &asset.clips[clip as usize];
    let cursor = cursor(cursors, asset, clip);
    sample_clip_soa(c, &asset.skeleton, time, cursor, &asset.rest_planes, pose)?;
    if let Some(r) = asset.root_joint {
        let mut t = pose.get(r as usize);
        hold_in_place(&mut t, asset.root_start(clip as usize));
        pose.set(r as usize, &t);
    }
    Ok(())
}

/// `pose` made relative to `reference` (an additive layer's pose), through `tmp`.
fn make_additive_in_place(
    pose: &mut [Transform],
    reference: &[Transform],
    tmp: &mut Vec<Transform>,
) -> Result<(), SimError> {
    tmp.resize(pose.len(), Transform::IDENTITY);
    make_additive(pose, reference, tmp)?;
    pose.copy_from_slice(tmp);
    Ok(())
}

/// Per joint: `out = lerp(out, other, a · mask_j)` (rotations by normalised lerp on the
/// shortest arc).
fn lerp_pose(out: &mut [Transform], other: &[Transform], a: f32, mask: Option<&[f32]>) {
    for (j, (o, p)) in out.iter_mut().zip(other).enumerate() {
        let w = a * mask.map_or(1.0, |m| m[j]);
        if w <= 0.0 {
            continue;
        }
        if w >= 1.0 {
            *o = *p;
            continue;
        }
        // Shortest arc: `lerp_quat` flips `p` onto `o`'s hemisphere.
        o.rotation = lerp_quat(o.rotation, p.rotation, w);
        o.translation = o.translation.lerp(p.translation, w);
        o.scale = o.scale.lerp(p.scale, w);
    }
}

/// Per weight: `out += (other − out) · a`.
fn lerp_morph(out: &mut [f32], other: &[f32], a: f32) {
    for (o, v) in out.iter_mut().zip(other) {
        *o += (v - *o) * a;
    }
}
