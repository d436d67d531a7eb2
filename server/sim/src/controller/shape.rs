//! [`Controller::single_clip`]: whether this tick's pose is one clip as sampled, the shape the
//! Evaluate stage batches (`batch_evaluate.rs`).

use super::{Controller, Layer, Source};
use crate::character_asset::{CharacterAsset, LayerKind};

impl Controller {
    /// The clip and clip time when [`Controller::evaluate`] would write exactly that clip's
    /// sample with the root held in place and nothing else: the base layer is a full
    /// (unmasked, override) layer at weight 1 or more playing one clip entry, every other
    /// layer is skipped (empty or at weight 0 or less), and the skeleton has no morph
    /// weights. `None` for every other shape.
    pub fn single_clip(&self, asset: &CharacterAsset) -> Option<(u16, f32)> {
        let (base, others) = self.layers.split_first()?;
        let def = asset.layers.first()?;
        // The layers `evaluate` skips.
        let skipped = |l: &Layer| l.entries.is_empty() || l.weight.value() <= 0.0;
        let plain_base = def.kind == LayerKind::Override
            && def.mask.is_none()
            && base.weight.value() >= 1.0
            && base.entries.len() == 1;
        if !plain_base || !others.iter().all(skipped) || asset.skeleton.morph_weight_count() > 0 {
            return None;
        }
        match &base.entries[0].source {
            Source::Clip { clip, head } => Some((*clip, head.clip_time())),
            Source::Space { .. } => None,
        }
    }
}
