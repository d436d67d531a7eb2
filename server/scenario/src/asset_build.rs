//! Building a scenario's `[[asset]]` into a [`CharacterAsset`]: the main file and the
//! clips of the same rig from other files (each scaled and turned upright as the asset's
//! `scale` and `up_axis` say, so skeleton, meshes and clips agree), authored offsets as one-key clips, layers, root
//! motion, the ragdoll, markers, blend spaces and IK chains, in that order (the first
//! problem in that order is the one reported).

use std::sync::Arc;

use rigstream_anim::glam::{EulerRot, Quat, Vec3};
use rigstream_anim::{Clip, Interpolation, JointMask, Skeleton, Track};
use rigstream_assets::{Asset, ImportTransform, UpAxis};
use rigstream_sim::rigstream_physics::{Overrides, RagdollDef, RigInput};
use rigstream_sim::{BlendSpace, CharacterAsset, IkChain, LayerDef, LayerKind};
use toml::Spanned;

use crate::ScenarioError;
use crate::format::{AssetDef, BlendSpaceSpec, IkSpec, LayerSpec, MAX_SCALE, OffsetSpec};
use crate::resolve::{Ctx, clip_of, joint_of};

/// Builds one asset definition.
pub(crate) fn build_asset(ctx: &Ctx<'_>, def: &AssetDef) -> Result<CharacterAsset, ScenarioError> {
    let placement = import_transform(ctx, def)?;
    let imported = import(ctx, &def.file, def.unit_scale, placement)?;
    let sk = &imported.skeleton;
    let owner = def.name.get_ref();
    // Clips: the file's own, more from files of the same rig, then the authored offsets.
    let mut clips = imported.clips.clone();
    clips.extend(extra_clips(ctx, def, &imported)?);
    let mut offset_clips = Vec::with_capacity(def.offsets.len());
    for o in &def.offsets {
        offset_clips.push(clips.len());
        clips.push(offset_clip(ctx, def, sk, o)?);
    }
    // The controller's layers and the root-motion joint.
    let layers = layers(ctx, owner, sk, &def.layers)?;
    let root = match &def.root_motion {
        None => None,
        Some(j) => Some(joint_of(ctx, sk, owner, j)?),
    };
    let mut asset = CharacterAsset::new(owner.clone(), sk.clone(), clips, layers, root)
        .map_err(|e| ctx.err(def.name.span(), e.to_string()))?;
    // What the character asset carries beside its clips.
    asset.ragdoll = ragdoll_of(ctx, def, &imported, &asset.clips)?;
    asset.morph_names = imported
        .morph_target_names
        .iter()
        .flatten()
        .cloned()
        .collect();
    for c in offset_clips {
        asset
            .use_rest_as_reference(c)
            .map_err(|e| ctx.err(def.name.span(), e.to_string()))?;
    }
    // Markers, blend spaces and IK chains, which name the clips and joints above.
    for m in &def.markers {
        let clip = clip_of(ctx, &asset, &m.clip)?;
        asset
            .add_marker(clip as usize, &m.name, *m.time.get_ref())
            .map_err(|e| ctx.err(m.time.span(), e.to_string()))?;
    }
    for b in &def.blend_spaces {
        let space = blend_space(ctx, &asset, b)?;
        asset.blend_spaces.push(space);
    }
    for ik in &def.ik {
        let chain = ik_chain(ctx, &asset, ik)?;
        asset.ik.push(chain);
    }
    Ok(asset)
}

/// The asset's `scale` and `up_axis`, checked where they are written.
pub(crate) fn import_transform(
    ctx: &Ctx<'_>,
    def: &AssetDef,
) -> Result<ImportTransform, ScenarioError> {
    let scale = match &def.scale {
        None => 1.0,
        Some(s) if (f32::MIN_POSITIVE..=MAX_SCALE).contains(s.get_ref()) => *s.get_ref(),
        Some(s) => {
            return Err(ctx.err(
                s.span(),
                format!(
                    "scale must be a finite number > 0 and at most {MAX_SCALE} (metres per \
                     file unit), got {}",
                    s.get_ref()
                ),
            ));
        }
    };
    let up_axis = match &def.up_axis {
        None => UpAxis::Y,
        Some(a) => UpAxis::from_name(a.get_ref()).ok_or_else(|| {
            ctx.err(
                a.span(),
                format!("unknown up_axis `{}`; use y or z", a.get_ref()),
            )
        })?,
    };
    Ok(ImportTransform { scale, up_axis })
}

/// Imports a file the scenario names and applies the asset's scale and up axis, the error
/// at the file's name.
fn import(
    ctx: &Ctx<'_>,
    file: &Spanned<String>,
    unit_scale: f32,
    placement: ImportTransform,
) -> Result<Asset, ScenarioError> {
    let asset = (ctx.resolve)(file.get_ref(), unit_scale).map_err(|e| ctx.err(file.span(), e))?;
    placement
        .apply(asset)
        .map_err(|e| ctx.err(file.span(), e.to_string()))
}

/// The first clip of each of `clips`' files, renamed; each file must have the main file's
/// joints.
fn extra_clips(
    ctx: &Ctx<'_>,
    def: &AssetDef,
    imported: &Asset,
) -> Result<Vec<Clip>, ScenarioError> {
    let mut clips = Vec::with_capacity(def.clips.len());
    for extra in &def.clips {
        let other = import(
            ctx,
            &extra.file,
            def.unit_scale,
            import_transform(ctx, def)?,
        )?;
        if other.skeleton.names() != imported.skeleton.names() {
            return Err(ctx.err(
                extra.file.span(),
                format!(
                    "{} has other joints than {}: clips must come from the same rig",
                    extra.file.get_ref(),
                    def.file.get_ref()
                ),
            ));
        }
        let mut c = other
            .clips
            .into_iter()
            .next()
            .ok_or_else(|| ctx.err(extra.file.span(), "the file has no clip"))?;
        c.name = extra.name.clone();
        clips.push(c);
    }
    Ok(clips)
}

/// An authored offset as a one-key clip: per joint, the rest rotation then the offset's
/// Euler rotation (x, y, z), and the rest translation plus the offset's.
fn offset_clip(
    ctx: &Ctx<'_>,
    def: &AssetDef,
    sk: &Skeleton,
    o: &OffsetSpec,
) -> Result<Clip, ScenarioError> {
    let mut rotations = Vec::with_capacity(o.joints.len());
    let mut translations = Vec::with_capacity(o.joints.len());
    for j in &o.joints {
        let joint = joint_of(ctx, sk, def.name.get_ref(), &j.joint)?;
        let rest = sk.rest_pose()[joint as usize];
        let [x, y, z] = j.rotate_deg.map(f32::to_radians);
        let q = rest.rotation * Quat::from_euler(EulerRot::XYZ, x, y, z);
        let t = rest.translation + Vec3::from_array(j.translate);
        let label = |what: &str| format!("{}/{}/{what}", o.name, j.joint.get_ref());
        let err = |e: rigstream_anim::AnimError| ctx.err(j.joint.span(), e.to_string());
        rotations.push(
            Track::new(
                joint,
                Interpolation::Linear,
                vec![0.0],
                vec![q],
                1,
                &label("r"),
            )
            .map_err(err)?,
        );
        translations.push(
            Track::new(
                joint,
                Interpolation::Linear,
                vec![0.0],
                vec![t],
                1,
                &label("t"),
            )
            .map_err(err)?,
        );
    }
    Clip::new(
        o.name.clone(),
        translations,
        rotations,
        vec![],
        vec![],
        sk.joint_count(),
        sk.morph_slots().len(),
    )
    .map_err(|e| ctx.err(def.name.span(), e.to_string()))
}

/// The controller layers (one `base` override layer when none are given).
fn layers(
    ctx: &Ctx<'_>,
    owner: &str,
    sk: &Skeleton,
    specs: &[LayerSpec],
) -> Result<Vec<LayerDef>, ScenarioError> {
    let mut layers = Vec::with_capacity(specs.len().max(1));
    for l in specs {
        let kind = match l.kind.as_ref().map(|k| (k.get_ref().as_str(), k.span())) {
            None | Some(("override", _)) => LayerKind::Override,
            Some(("additive", _)) => LayerKind::Additive,
            Some((other, span)) => {
                return Err(ctx.err(
                    span,
                    format!("unknown layer kind `{other}`; use override or additive"),
                ));
            }
        };
        let mask = if l.mask.is_empty() {
            None
        } else {
            for m in &l.mask {
                joint_of(ctx, sk, owner, m)?;
            }
            let roots: Vec<&str> = l.mask.iter().map(|m| m.get_ref().as_str()).collect();
            Some(Arc::new(
                JointMask::from_subtrees(sk, &roots)
                    .map_err(|e| ctx.err(l.mask[0].span(), e.to_string()))?,
            ))
        };
        layers.push(LayerDef {
            name: l.name.clone(),
            kind,
            mask,
            sync: l.sync,
        });
    }
    if layers.is_empty() {
        layers.push(LayerDef {
            name: "base".into(),
            ..Default::default()
        });
    }
    Ok(layers)
}

/// The asset's ragdoll: built for every rig the builder accepts (a few milliseconds), with
/// the scenario's overrides; an error only when overrides were given and do not fit.
fn ragdoll_of(
    ctx: &Ctx<'_>,
    def: &AssetDef,
    imported: &Asset,
    clips: &[Clip],
) -> Result<Option<Arc<RagdollDef>>, ScenarioError> {
    let input = RigInput {
        candidates: imported.body_candidates(),
        points: imported.rest_vertices(),
        motion: RigInput::sample_motion(&imported.skeleton, clips, 30),
    };
    let from_file = ragdoll_file(ctx, def)?;
    let given = def.ragdoll.is_some() || from_file.is_some();
    let overrides = def.ragdoll.clone().or(from_file).unwrap_or_default();
    match RagdollDef::build(
        &imported.skeleton,
        &imported.neutral_pose(),
        &input,
        &overrides,
    ) {
        Ok(r) => Ok(Some(Arc::new(r))),
        Err(e) if given => Err(ctx.err(def.name.span(), e.to_string())),
        Err(_) => Ok(None),
    }
}

/// The overrides of `ragdoll_file`, read next to the scenario (only from disk, and not
/// beside an inline `ragdoll`).
fn ragdoll_file(ctx: &Ctx<'_>, def: &AssetDef) -> Result<Option<Overrides>, ScenarioError> {
    let Some(f) = &def.ragdoll_file else {
        return Ok(None);
    };
    if def.ragdoll.is_some() {
        return Err(ctx.err(f.span(), "give `ragdoll` or `ragdoll_file`, not both"));
    }
    let read = ctx.read_text.ok_or_else(|| {
        ctx.err(
            f.span(),
            "`ragdoll_file` is read only for scenarios loaded from disk; inline it as `ragdoll = { … }`",
        )
    })?;
    let text = read(f.get_ref()).map_err(|e| ctx.err(f.span(), e))?;
    let overrides: Overrides = toml::from_str(&text)
        .map_err(|e| ctx.err(f.span(), format!("{}: {}", f.get_ref(), e.message())))?;
    overrides
        .validate()
        .map_err(|e| ctx.err(f.span(), format!("{}: {e}", f.get_ref())))?;
    Ok(Some(overrides))
}

/// A blend space: 1 or 2 coordinates per point, the same count for all, sorted.
fn blend_space(
    ctx: &Ctx<'_>,
    asset: &CharacterAsset,
    b: &BlendSpaceSpec,
) -> Result<BlendSpace, ScenarioError> {
    let dims = b.points.first().map_or(1, |p| p.at.get_ref().len());
    let mut points = Vec::with_capacity(b.points.len());
    for p in &b.points {
        let at = p.at.get_ref();
        if at.len() != dims || !(1..=2).contains(&at.len()) || at.iter().any(|v| !v.is_finite()) {
            return Err(ctx.err(
                p.at.span(),
                format!(
                    "blend space `{}`: every point needs 1 or 2 finite coordinates, all the \
                     same count",
                    b.name
                ),
            ));
        }
        points.push((
            clip_of(ctx, asset, &p.clip)?,
            [at[0], at.get(1).copied().unwrap_or(0.0)],
        ));
    }
    Ok(BlendSpace {
        name: b.name.clone(),
        dims: dims as u8,
        points,
    }
    .sorted())
}

/// An IK chain: two-bone (root, mid, tip, bend limits) or look-at (joint, forward axis,
/// largest turn).
fn ik_chain(ctx: &Ctx<'_>, asset: &CharacterAsset, ik: &IkSpec) -> Result<IkChain, ScenarioError> {
    let name = &asset.name;
    match ik.kind.get_ref().as_str() {
        "two_bone" => {
            let j = |f: &Option<Spanned<String>>, what: &str| match f {
                Some(s) => joint_of(ctx, &asset.skeleton, name, s),
                None => Err(ctx.err(
                    ik.kind.span(),
                    format!("two_bone chain `{}` needs `{what}`", ik.name),
                )),
            };
            let bend = ik.bend_deg.unwrap_or([5.0, 180.0]);
            Ok(IkChain::TwoBone {
                name: ik.name.clone(),
                root: j(&ik.root, "root")?,
                mid: j(&ik.mid, "mid")?,
                tip: j(&ik.tip, "tip")?,
                bend_limits: (bend[0].to_radians(), bend[1].to_radians()),
            })
        }
        "look_at" => {
            let Some(s) = &ik.joint else {
                return Err(ctx.err(
                    ik.kind.span(),
                    format!("look_at chain `{}` needs `joint`", ik.name),
                ));
            };
            Ok(IkChain::LookAt {
                name: ik.name.clone(),
                joint: joint_of(ctx, &asset.skeleton, name, s)?,
                forward: Vec3::from_array(ik.forward.unwrap_or([0.0, 0.0, 1.0]))
                    .normalize_or_zero(),
                max_angle: ik.max_angle_deg.unwrap_or(70.0).to_radians(),
            })
        }
        other => Err(ctx.err(
            ik.kind.span(),
            format!("unknown IK kind `{other}`; use two_bone or look_at"),
        )),
    }
}
