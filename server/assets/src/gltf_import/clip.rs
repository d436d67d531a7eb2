//! Stage 7: animations as clips. Each channel's key times and values are checked (types,
//! key cap, decoded bytes) before the `gltf` readers see them, then become one track; a
//! morph-weights track must hold one value per target of its node's morph slot. Markers
//! come from the animation's `extras`.

use gltf::accessor::{DataType, Dimensions};
use gltf::animation::util::ReadOutputs;
use gltf::animation::{Interpolation as GltfInterp, Property};
use rigstream_anim::glam::{Quat, Vec3};
use rigstream_anim::{Clip, Interpolation, Skeleton, Track};

use crate::AssetError;

use super::{Importer, Scene};

/// Component types a rotation or weights output may have (float, or normalised integers).
const NORMALIZED: [DataType; 5] = [
    DataType::F32,
    DataType::I8,
    DataType::U8,
    DataType::I16,
    DataType::U16,
];

/// One clip's tracks as its channels are read.
#[derive(Default)]
struct Tracks {
    translations: Vec<Track<Vec3>>,
    rotations: Vec<Track<Quat>>,
    scales: Vec<Track<Vec3>>,
    weights: Vec<Track<f32>>,
}

impl Importer<'_> {
    /// Every animation as a clip, under the clip cap.
    pub(super) fn read_clips(
        &mut self,
        scene: &Scene<'_>,
        skeleton: &Skeleton,
    ) -> Result<Vec<Clip>, AssetError> {
        let animations: Vec<_> = scene.doc.animations().collect();
        if animations.len() as u64 > self.limits.max_clips {
            return Err(self.too_large(
                "animations",
                self.limits.max_clips,
                animations.len() as u64,
            ));
        }
        let mut clips = Vec::new();
        for anim in animations {
            clips.push(self.read_clip(&anim, scene, skeleton)?);
        }
        Ok(clips)
    }

    fn read_clip(
        &mut self,
        anim: &gltf::Animation<'_>,
        scene: &Scene<'_>,
        skeleton: &Skeleton,
    ) -> Result<Clip, AssetError> {
        let name = anim
            .name()
            .map(str::to_string)
            .unwrap_or_else(|| format!("animation{}", anim.index()));
        let mut tracks = Tracks::default();
        for channel in anim.channels() {
            self.read_channel(&channel, &name, scene, skeleton, &mut tracks)?;
        }
        let mut clip = Clip::new(
            name,
            tracks.translations,
            tracks.rotations,
            tracks.scales,
            tracks.weights,
            skeleton.joint_count(),
            skeleton.morph_slots().len(),
        )
        .map_err(|e| self.anim(e))?;
        clip.markers = markers_from_extras(anim, clip.duration());
        Ok(clip)
    }

    /// One channel of animation `clip` as a track in `tracks` (a weights channel on a node
    /// without a morph slot is skipped).
    fn read_channel(
        &mut self,
        channel: &gltf::animation::Channel<'_>,
        clip: &str,
        scene: &Scene<'_>,
        skeleton: &Skeleton,
        tracks: &mut Tracks,
    ) -> Result<(), AssetError> {
        let sampler = channel.sampler();
        let node = channel.target().node().index();
        let joint = scene.joint_of_node[node];
        let interp = match sampler.interpolation() {
            GltfInterp::Step => Interpolation::Step,
            GltfInterp::Linear => Interpolation::Linear,
            GltfInterp::CubicSpline => Interpolation::CubicSpline,
        };
        let output = self.check_keys(&sampler)?;
        let reader = channel.reader(|b| scene.buffers.get(b.index()).map(Vec::as_slice));
        let times: Vec<f32> = reader
            .read_inputs()
            .ok_or_else(|| self.gltf_err("animation sampler without input"))?
            .collect();
        let property = channel.target().property();
        let label = format!(
            "{} of node {node} in animation `{clip}`",
            prop_name(property)
        );
        // Check the output accessor's type before the gltf crate reads it (its readers
        // assert the element size: found by the import_gltf fuzzer).
        let (dims, types): (&[Dimensions], &[DataType]) = match property {
            Property::Translation | Property::Scale => (&[Dimensions::Vec3], &[DataType::F32]),
            Property::Rotation => (&[Dimensions::Vec4], &NORMALIZED),
            Property::MorphTargetWeights => (&[Dimensions::Scalar], &NORMALIZED),
        };
        self.expect(&output, dims, types, "animation output")?;
        let outputs = reader
            .read_outputs()
            .ok_or_else(|| self.gltf_err("animation sampler without output"))?;
        let anim = |e| self.anim(e);
        match (property, outputs) {
            (Property::Translation, ReadOutputs::Translations(it)) => {
                let v = it.map(Vec3::from).collect();
                let track = Track::new(joint, interp, times, v, 1, &label).map_err(anim)?;
                tracks.translations.push(track);
            }
            (Property::Rotation, ReadOutputs::Rotations(it)) => {
                let v = it.into_f32().map(Quat::from_array).collect();
                let track = Track::new(joint, interp, times, v, 1, &label).map_err(anim)?;
                tracks.rotations.push(track);
            }
            (Property::Scale, ReadOutputs::Scales(it)) => {
                let v = it.map(Vec3::from).collect();
                let track = Track::new(joint, interp, times, v, 1, &label).map_err(anim)?;
                tracks.scales.push(track);
            }
            (Property::MorphTargetWeights, ReadOutputs::MorphTargetWeights(it)) => {
                let Some(slot) = scene.slot_of_node[node] else {
                    return Ok(());
                };
                let values = it.into_f32().collect();
                let track = self.weights_track(slot, interp, times, values, &label, skeleton)?;
                tracks.weights.push(track);
            }
            _ => {
                return Err(self.gltf_err(format!("{label}: output type does not match the path")));
            }
        }
        Ok(())
    }

    /// A sampler's key times are f32 scalars under the key cap, and its keys count against
    /// the decoded bytes; returns its output accessor.
    fn check_keys<'a>(
        &mut self,
        sampler: &gltf::animation::Sampler<'a>,
    ) -> Result<gltf::Accessor<'a>, AssetError> {
        let input = sampler.input();
        self.expect(
            &input,
            &[Dimensions::Scalar],
            &[DataType::F32],
            "animation input",
        )?;
        if input.count() as u64 > self.limits.max_keys {
            return Err(self.too_large(
                "keys in one track",
                self.limits.max_keys,
                input.count() as u64,
            ));
        }
        let output = sampler.output();
        self.count_decoded(output.count() as u64 * 16 + input.count() as u64 * 4)?;
        Ok(output)
    }

    /// A morph-weights track for morph slot `slot`, whose keys must each hold one weight per
    /// target of the slot (three per target for cubic splines: tangents and value).
    fn weights_track(
        &self,
        slot: usize,
        interp: Interpolation,
        times: Vec<f32>,
        values: Vec<f32>,
        label: &str,
        skeleton: &Skeleton,
    ) -> Result<Track<f32>, AssetError> {
        let per_key = if interp == Interpolation::CubicSpline {
            3
        } else {
            1
        };
        let width = if times.is_empty() {
            0
        } else {
            values.len() / (times.len() * per_key)
        };
        let expected = skeleton.morph_slots()[slot].defaults.len();
        if width != expected {
            return Err(self.gltf_err(format!(
                "{label}: {} values for {} keys do not match the mesh's {expected} morph targets",
                values.len(),
                times.len()
            )));
        }
        Track::new(slot as u16, interp, times, values, width, label).map_err(|e| self.anim(e))
    }
}

/// Markers from an animation's `extras`: `{"markers": [{"name": "left_foot", "time": 0.4}]}`
/// or `{"markers": {"left_foot": 0.4}}` (the convention rigstream reads; markers outside the
/// clip or with non-finite times are dropped, at most 256 are kept).
fn markers_from_extras(anim: &gltf::Animation<'_>, duration: f32) -> Vec<(String, f32)> {
    let Some(v) = anim
        .extras()
        .as_ref()
        .and_then(|raw| serde_json::from_str::<serde_json::Value>(raw.get()).ok())
    else {
        return Vec::new();
    };
    let mut out: Vec<(String, f32)> = match v.get("markers") {
        Some(serde_json::Value::Array(list)) => list
            .iter()
            .filter_map(|m| {
                Some((
                    m.get("name")?.as_str()?.to_owned(),
                    m.get("time")?.as_f64()? as f32,
                ))
            })
            .collect(),
        Some(serde_json::Value::Object(map)) => map
            .iter()
            .filter_map(|(k, t)| Some((k.clone(), t.as_f64()? as f32)))
            .collect(),
        _ => Vec::new(),
    };
    out.retain(|(n, t)| t.is_finite() && (0.0..=duration).contains(t) && n.len() <= 256);
    out.truncate(256);
    out
}

fn prop_name(p: Property) -> &'static str {
    match p {
        Property::Translation => "translation",
        Property::Rotation => "rotation",
        Property::Scale => "scale",
        Property::MorphTargetWeights => "weights",
    }
}
