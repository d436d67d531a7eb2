//! What the server tells clients about an imported asset and the events of its
//! characters, in wire types.

use rigstream_anim::NO_PARENT;
use rigstream_assets::Asset;
use rigstream_proto::v1 as pb;

use crate::transform::transform;

/// The skeleton description of an imported asset (without a codec layout).
pub fn skeleton_description(hash: &str, asset: &Asset) -> pb::SkeletonDescription {
    let sk = &asset.skeleton;
    let joints = sk
        .names()
        .iter()
        .zip(sk.parents())
        .zip(sk.rest_pose())
        .zip(&asset.source_index)
        .map(|(((name, &parent), rest), &source)| pb::Joint {
            name: name.clone(),
            source_index: source as u32,
            parent: if parent == NO_PARENT {
                -1
            } else {
                i32::from(parent)
            },
            rest: Some(transform(rest)),
        })
        .collect();
    let skins = asset
        .skins
        .iter()
        .map(|s| pb::Skin {
            name: s.name.clone().unwrap_or_default(),
            joints: s.joints.iter().map(|&j| u32::from(j)).collect(),
            inverse_bind_matrices: s
                .inverse_bind
                .iter()
                .flat_map(|m| m.to_cols_array())
                .collect(),
        })
        .collect();
    let morph_sets = sk
        .morph_slots()
        .iter()
        .enumerate()
        .map(|(i, m)| pb::MorphSet {
            joint: u32::from(m.joint),
            target_names: asset.morph_target_names.get(i).cloned().unwrap_or_default(),
            default_weights: m.defaults.clone(),
        })
        .collect();
    pb::SkeletonDescription {
        asset_hash: hash.to_owned(),
        joints,
        skins,
        morph_sets,
        codec_layout: Vec::new(),
        skeleton_id: 0,
    }
}

/// The wire event kind.
pub fn event_kind(k: rigstream_sim::EventKind) -> pb::EventKind {
    use rigstream_sim::EventKind as K;
    match k {
        K::ClipStarted => pb::EventKind::ClipStarted,
        K::ClipEnded => pb::EventKind::ClipEnded,
        K::ClipLooped => pb::EventKind::ClipLooped,
        K::MarkerReached => pb::EventKind::Marker,
        K::FadeFinished => pb::EventKind::FadeFinished,
        K::BlendTransition => pb::EventKind::BlendTransition,
        K::Impact => pb::EventKind::Impact,
        K::BlendedBack => pb::EventKind::BlendedBack,
    }
}
