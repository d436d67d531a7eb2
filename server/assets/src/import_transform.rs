//! A uniform scale and an up-axis change applied to a whole imported [`Asset`], so its
//! skeleton, skins, meshes and clips stay in agreement: a glTF authored in centimetres or
//! with +Z up becomes a character in metres with +Y up.
//!
//! With `C = R·S` (R the up-axis rotation, S the uniform scale s), the transformed asset
//! skins every vertex to `C` times where the original put it, and every joint keeps unit
//! scale: each joint's local translation is scaled by s (`S·l·S⁻¹`), each root joint is
//! also turned by R (`R·S·l·S⁻¹`), so model-space joints become `R·S·M·S⁻¹`. Inverse binds
//! become `S·B⁻¹·S⁻¹·R⁻¹`, skinned vertices (in model space) `R·S·v`, and rigid meshes'
//! vertices (in their joint's space) `S·v`. Rotations of joints below the roots do not
//! change, so joint-space directions a scenario names (look-at axes, offsets) still hold.

use rigstream_anim::glam::{Mat4, Quat, Vec3};
use rigstream_anim::{Clip, MeshPrimitive, NO_PARENT, Skeleton, Track, Transform};

use crate::{Asset, AssetError};

/// Which axis of the file points up. Every transformed asset has +Y up.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum UpAxis {
    /// +Y up, as glTF specifies: nothing turns.
    #[default]
    Y,
    /// +Z up (many DCC exports and mocap files): turned -90° about X, so +Z becomes +Y
    /// and +Y becomes -Z.
    Z,
}

impl UpAxis {
    /// The axis `name` names: `y` or `z` (any case).
    pub fn from_name(name: &str) -> Option<Self> {
        match name.to_ascii_lowercase().as_str() {
            "y" => Some(Self::Y),
            "z" => Some(Self::Z),
            _ => None,
        }
    }

    /// The rotation that brings this axis to +Y.
    pub fn to_y_up(self) -> Quat {
        match self {
            Self::Y => Quat::IDENTITY,
            Self::Z => Quat::from_rotation_x(-std::f32::consts::FRAC_PI_2),
        }
    }
}

/// A uniform scale then an up-axis change, applied to a whole asset at import.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImportTransform {
    /// Metres per file unit (multiplies every length).
    pub scale: f32,
    /// The file's up axis.
    pub up_axis: UpAxis,
}

impl Default for ImportTransform {
    fn default() -> Self {
        Self {
            scale: 1.0,
            up_axis: UpAxis::Y,
        }
    }
}

impl ImportTransform {
    /// Whether applying it changes nothing (scale 1, +Y up): the asset is returned as it is,
    /// bit for bit.
    pub fn is_identity(&self) -> bool {
        self.scale == 1.0 && self.up_axis == UpAxis::Y
    }

    /// The asset with every length scaled and its up axis turned to +Y.
    ///
    /// # Errors
    /// [`AssetError::Unsupported`] for a scale that is not finite and positive;
    /// [`AssetError::Anim`] when a scaled value leaves f32's range.
    pub fn apply(&self, asset: Asset) -> Result<Asset, AssetError> {
        if self.is_identity() {
            return Ok(asset);
        }
        if !(self.scale.is_finite() && self.scale > 0.0) {
            return Err(AssetError::Unsupported {
                file: asset.name,
                detail: format!("scale must be finite and > 0, got {}", self.scale),
            });
        }
        let file = asset.name.clone();
        let anim = |source| AssetError::Anim {
            file: file.clone(),
            source,
        };
        let rot = self.up_axis.to_y_up();
        let s = self.scale;
        let roots: Vec<bool> = asset
            .skeleton
            .parents()
            .iter()
            .map(|&p| p == NO_PARENT)
            .collect();
        let mut out = asset;
        // Skeleton: every rest translation scaled, the roots turned.
        out.skeleton = skeleton(&out.skeleton, &roots, rot, s).map_err(anim)?;
        // Clips: the same for every key.
        out.clips = out
            .clips
            .iter()
            .map(|c| clip(c, &roots, rot, s, &out.skeleton))
            .collect::<Result<_, _>>()
            .map_err(anim)?;
        // Skins: S·B⁻¹·S⁻¹·R⁻¹ for every inverse bind.
        let post = Mat4::from_scale(Vec3::splat(1.0 / s)) * Mat4::from_quat(rot.inverse());
        let pre = Mat4::from_scale(Vec3::splat(s));
        for skin in &mut out.skins {
            for ib in &mut skin.inverse_bind {
                *ib = pre * *ib * post;
            }
        }
        // Meshes: skinned ones in model space (R·S·v), rigid ones in their joint's (S·v).
        for m in &mut out.meshes {
            let skinned = m.skin.is_some() && m.primitive.influences.is_some();
            let turn = if skinned { rot } else { Quat::IDENTITY };
            primitive(&mut m.primitive, turn, s);
        }
        out.unit_scale *= s;
        Ok(out)
    }
}

/// A rest (or key) transform of joint `root`-or-not under the import transform.
fn joint_transform(t: &Transform, root: bool, rot: Quat, s: f32) -> Transform {
    if root {
        Transform {
            translation: rot * (t.translation * s),
            rotation: rot * t.rotation,
            scale: t.scale,
        }
    } else {
        Transform {
            translation: t.translation * s,
            ..*t
        }
    }
}

fn skeleton(
    sk: &Skeleton,
    roots: &[bool],
    rot: Quat,
    s: f32,
) -> Result<Skeleton, rigstream_anim::AnimError> {
    let rest = sk
        .rest_pose()
        .iter()
        .zip(roots)
        .map(|(t, &root)| joint_transform(t, root, rot, s))
        .collect();
    let slots = sk
        .morph_slots()
        .iter()
        .map(|m| (m.joint, m.defaults.clone()))
        .collect();
    Skeleton::new(sk.names().to_vec(), sk.parents().to_vec(), rest)?.with_morph_slots(slots)
}

/// A track with every value mapped (tangents of cubic-spline keys too: the maps are linear).
fn remap<T: rigstream_anim::clip::TrackValue>(
    t: &Track<T>,
    label: &str,
    f: impl Fn(T) -> T,
) -> Result<Track<T>, rigstream_anim::AnimError> {
    Track::new(
        t.target(),
        t.interpolation(),
        t.times().to_vec(),
        t.values().iter().map(|&v| f(v)).collect(),
        t.width(),
        label,
    )
}

fn clip(
    c: &Clip,
    roots: &[bool],
    rot: Quat,
    s: f32,
    sk: &Skeleton,
) -> Result<Clip, rigstream_anim::AnimError> {
    let is_root = |t: u16| roots.get(t as usize).copied().unwrap_or(false);
    let translations = c
        .translations()
        .iter()
        .map(|t| {
            let root = is_root(t.target());
            remap(t, &format!("{}/t{}", c.name, t.target()), |v| {
                if root { rot * (v * s) } else { v * s }
            })
        })
        .collect::<Result<_, _>>()?;
    let rotations = c
        .rotations()
        .iter()
        .map(|t| {
            let root = is_root(t.target());
            remap(t, &format!("{}/r{}", c.name, t.target()), |q| {
                if root { rot * q } else { q }
            })
        })
        .collect::<Result<_, _>>()?;
    let mut out = Clip::new(
        c.name.clone(),
        translations,
        rotations,
        c.scales().to_vec(),
        c.morph_weights().to_vec(),
        sk.joint_count(),
        sk.morph_slots().len(),
    )?;
    out.markers.clone_from(&c.markers);
    Ok(out)
}

/// Positions and position deltas scaled by `s` and turned by `turn`, directions turned.
fn primitive(p: &mut MeshPrimitive, turn: Quat, s: f32) {
    let point = |v: &mut Vec3| *v = turn * (*v * s);
    let dir = |v: &mut Vec3| *v = turn * *v;
    p.positions.iter_mut().for_each(point);
    if let Some(n) = &mut p.normals {
        n.iter_mut().for_each(dir);
    }
    if let Some(t) = &mut p.tangents {
        for v in t {
            *v = (turn * v.truncate()).extend(v.w);
        }
    }
    for target in &mut p.morph_targets {
        if let Some(d) = &mut target.positions {
            d.iter_mut().for_each(point);
        }
        if let Some(d) = &mut target.normals {
            d.iter_mut().for_each(dir);
        }
        if let Some(d) = &mut target.tangents {
            d.iter_mut().for_each(dir);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Limits, evaluate, import_file};
    use rigstream_anim::SkinningMethod;

    fn asset(name: &str) -> Asset {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../assets")
            .join(name);
        import_file(&path, 1.0, &Limits::default()).unwrap()
    }

    /// Every deformed vertex of `a` at `t` seconds into clip 0.
    fn vertices(a: &Asset, t: f32) -> Vec<Vec3> {
        let e = evaluate(a, Some(0), t, SkinningMethod::Linear).unwrap();
        e.meshes.into_iter().flat_map(|m| m.positions).collect()
    }

    #[test]
    fn the_identity_returns_the_asset_unchanged() {
        let fox = asset("Fox.glb");
        assert_eq!(ImportTransform::default().apply(fox.clone()).unwrap(), fox);
    }

    #[test]
    fn a_scaled_and_turned_asset_skins_every_vertex_to_the_transformed_place() {
        for (file, scale, up) in [
            ("Fox.glb", 0.01, UpAxis::Y),
            ("CesiumMan.glb", 2.0, UpAxis::Z),
            ("AnimatedMorphCube.glb", 0.5, UpAxis::Z),
        ] {
            let a = asset(file);
            let tf = ImportTransform { scale, up_axis: up };
            let b = tf.apply(a.clone()).unwrap();
            let rot = up.to_y_up();
            for t in [0.0, 0.37] {
                let (va, vb) = (vertices(&a, t), vertices(&b, t));
                assert_eq!(va.len(), vb.len());
                let extent = va.iter().fold(0.0f32, |m, v| m.max(v.abs().max_element()));
                for (x, y) in va.iter().zip(&vb) {
                    let want = rot * (*x * scale);
                    assert!(
                        (want - *y).abs().max_element() <= 1e-4 * extent * scale.max(1.0),
                        "{file} at {t}: {want} vs {y}"
                    );
                }
            }
            assert!((b.unit_scale - scale).abs() < 1e-6);
        }
    }

    #[test]
    fn joints_below_the_roots_keep_their_rotations() {
        let a = asset("CesiumMan.glb");
        let b = ImportTransform {
            scale: 3.0,
            up_axis: UpAxis::Z,
        }
        .apply(a.clone())
        .unwrap();
        for (j, (x, y)) in a
            .skeleton
            .rest_pose()
            .iter()
            .zip(b.skeleton.rest_pose())
            .enumerate()
        {
            if a.skeleton.parent(j).is_some() {
                assert_eq!(x.rotation, y.rotation);
                assert!((x.translation * 3.0 - y.translation).length() < 1e-5);
            }
        }
    }

    #[test]
    fn a_scale_that_is_not_finite_and_positive_is_refused() {
        let a = asset("AnimatedMorphCube.glb");
        for bad in [0.0, -1.0, f32::NAN, f32::INFINITY] {
            let e = ImportTransform {
                scale: bad,
                up_axis: UpAxis::Y,
            }
            .apply(a.clone())
            .unwrap_err();
            assert!(
                e.to_string().contains("scale must be finite and > 0"),
                "{e}"
            );
        }
    }

    #[test]
    fn up_axis_names_are_y_and_z() {
        assert_eq!(UpAxis::from_name("Z"), Some(UpAxis::Z));
        assert_eq!(UpAxis::from_name("y"), Some(UpAxis::Y));
        assert_eq!(UpAxis::from_name("x"), None);
        let up = UpAxis::Z.to_y_up() * Vec3::Z;
        assert!((up - Vec3::Y).length() < 1e-6);
    }
}
