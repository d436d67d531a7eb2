//! A skeleton drawn as bones: an octahedron from every joint to each child and a small
//! diamond on every joint, as a mesh skinned to the skeleton at its rest pose. It is what
//! a renderer draws for an asset without a mesh (a BVH take), so any skeleton is visible.
//!
//! Every vertex is bound wholly to one joint (a bone to its parent joint, a diamond to its
//! joint), so the mesh follows any pose exactly as long as a child's local translation
//! keeps its rest length: the bone is rigid in its parent's frame.

use rigstream_anim::glam::{Affine3A, Mat4, Vec3, Vec3A};
use rigstream_anim::{Influences, MeshPrimitive, Skin, local_to_model};

use crate::{Asset, MeshInstance};

/// A bone's width as a share of its length.
const WIDTH_OF_LENGTH: f32 = 0.12;
/// The thinnest and thickest bone, as shares of the rest skeleton's extent (the diagonal
/// of its joints' box), so short bones stay visible and long ones stay bones.
const WIDTH_RANGE_OF_EXTENT: (f32, f32) = (0.006, 0.035);
/// Where a bone is widest, as a share of its length from the parent joint.
const WAIST: f32 = 0.18;
/// A joint diamond's radius as a share of the skeleton's extent.
const DIAMOND_OF_EXTENT: f32 = 0.012;

/// The bones of `asset`'s skeleton as a mesh and the skin that binds it: the skin lists
/// every joint, in skeleton order, with the inverse of its rest model matrix; the mesh is
/// unindexed with flat normals (three vertices per face). The mesh instance names skin
/// `skin_index` (where the caller puts the returned skin). `None` when the rest pose does
/// not go through forward kinematics or the skeleton is a single point.
pub fn bone_mesh(asset: &Asset, skin_index: usize) -> Option<(Skin, MeshInstance)> {
    let sk = &asset.skeleton;
    let n = sk.joint_count();
    let mut model = vec![Affine3A::IDENTITY; n];
    local_to_model(sk, sk.rest_pose(), &Affine3A::IDENTITY, &mut model).ok()?;
    let origins: Vec<Vec3> = model.iter().map(|m| Vec3::from(m.translation)).collect();
    let extent = extent_of(&origins);
    if extent.is_nan() || extent <= 1e-6 {
        return None;
    }
    let mut geometry = Geometry::default();
    for j in 0..n {
        if let Some(p) = sk.parent(j) {
            geometry.bone(&model[p], origins[p], origins[j], extent, p as u16);
        }
        geometry.diamond(origins[j], extent * DIAMOND_OF_EXTENT, j as u16);
    }
    let skin = Skin {
        name: Some("bones".into()),
        joints: (0..n as u16).collect(),
        inverse_bind: model.iter().map(|m| Mat4::from(m.inverse())).collect(),
    };
    let vertices = geometry.positions.len();
    let influences = Influences::new(1, geometry.joints, vec![1.0; vertices], vertices, n).ok()?;
    let primitive = MeshPrimitive {
        positions: geometry.positions,
        normals: Some(geometry.normals),
        tangents: None,
        uvs: None,
        indices: None,
        influences: Some(influences),
        morph_targets: Vec::new(),
    };
    let root = (0..n).find(|&j| sk.parent(j).is_none()).unwrap_or(0) as u16;
    let mesh = MeshInstance {
        joint: root,
        mesh_index: 0,
        mesh_name: Some("bones".into()),
        primitive_index: 0,
        skin: Some(skin_index),
        morph_slot: None,
        primitive,
        material: None,
    };
    Some((skin, mesh))
}

/// The diagonal of the points' bounding box.
fn extent_of(points: &[Vec3]) -> f32 {
    let (lo, hi) = points.iter().fold(
        (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)),
        |(lo, hi), p| (lo.min(*p), hi.max(*p)),
    );
    if points.is_empty() {
        0.0
    } else {
        (hi - lo).length()
    }
}

/// Triangles with flat normals and one joint per vertex.
#[derive(Default)]
struct Geometry {
    positions: Vec<Vec3>,
    normals: Vec<Vec3>,
    joints: Vec<u16>,
}

impl Geometry {
    /// One triangle, wound counter-clockwise seen from outside `centre`.
    fn triangle(&mut self, [a, b, c]: [Vec3; 3], centre: Vec3, joint: u16) {
        let mut normal = (b - a).cross(c - a).normalize_or_zero();
        let mut tri = [a, b, c];
        if normal.dot((a + b + c) / 3.0 - centre) < 0.0 {
            normal = -normal;
            tri.swap(1, 2);
        }
        for v in tri {
            self.positions.push(v);
            self.normals.push(normal);
            self.joints.push(joint);
        }
    }

    /// The octahedron from `from` to `to`, its square waist turned with the parent's x axis
    /// (so a twist of the parent shows).
    fn bone(&mut self, parent: &Affine3A, from: Vec3, to: Vec3, extent: f32, joint: u16) {
        let axis = to - from;
        let length = axis.length();
        if length < 1e-6 * extent.max(1e-6) {
            return;
        }
        let dir = axis / length;
        let (lo, hi) = WIDTH_RANGE_OF_EXTENT;
        let half = (length * WIDTH_OF_LENGTH).clamp(lo * extent, hi * extent) * 0.5;
        let e1 = perpendicular(dir, parent);
        let e2 = dir.cross(e1);
        let waist = from + axis * WAIST;
        let ring = [e1, e2, -e1, -e2].map(|e| waist + e * half);
        let centre = waist;
        for k in 0..4 {
            let (a, b) = (ring[k], ring[(k + 1) % 4]);
            self.triangle([from, a, b], centre, joint);
            self.triangle([to, b, a], centre, joint);
        }
    }

    /// A diamond of radius `r` on a joint, its points along the model axes.
    fn diamond(&mut self, at: Vec3, r: f32, joint: u16) {
        let ring = [Vec3::X, Vec3::Z, -Vec3::X, -Vec3::Z].map(|e| at + e * r);
        for k in 0..4 {
            let (a, b) = (ring[k], ring[(k + 1) % 4]);
            self.triangle([at + Vec3::Y * r, a, b], at, joint);
            self.triangle([at - Vec3::Y * r, b, a], at, joint);
        }
    }
}

/// A unit vector perpendicular to `dir`: the parent's x axis without its `dir` part, or its
/// z axis where x is along `dir`.
fn perpendicular(dir: Vec3, parent: &Affine3A) -> Vec3 {
    for axis in [parent.matrix3.x_axis, parent.matrix3.z_axis, Vec3A::Y] {
        let a = Vec3::from(axis);
        let p = a - dir * a.dot(dir);
        if p.length_squared() > 1e-8 {
            return p.normalize();
        }
    }
    dir.any_orthonormal_vector()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Limits, import_file};
    use std::path::Path;

    fn cmu() -> Asset {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/cmu_02_01_walk.bvh");
        import_file(&path, 0.056444, &Limits::default()).expect("the CMU walk imports")
    }

    #[test]
    fn every_bone_joins_its_joints_and_follows_a_pose() {
        let asset = cmu();
        let (skin, mesh) = bone_mesh(&asset, 0).expect("a drawable skeleton");
        let sk = &asset.skeleton;
        assert_eq!(skin.joints.len(), sk.joint_count());
        let p = &mesh.primitive;
        p.validate().expect("a valid primitive");
        assert_eq!(p.positions.len() % 3, 0);
        // Pose the mesh with the clip's frame 40: each bone's tip vertex lands on its child
        // joint's posed origin (skinned with the parent's matrix alone).
        let clip = &asset.clips[0];
        let mut local = sk.rest_pose().to_vec();
        let mut morph = Vec::new();
        let mut cursor = rigstream_anim::SamplingCursor::new(clip);
        rigstream_anim::sample_clip(clip, sk, 40.0 / 120.0, &mut cursor, &mut local, &mut morph)
            .unwrap();
        let mut posed = vec![Affine3A::IDENTITY; sk.joint_count()];
        local_to_model(sk, &local, &Affine3A::IDENTITY, &mut posed).unwrap();
        let inf = p.influences.as_ref().unwrap();
        let skinned: Vec<Vec3> = p
            .positions
            .iter()
            .zip(inf.joints())
            .map(|(v, &j)| {
                (Mat4::from(posed[j as usize]) * skin.inverse_bind[j as usize]).transform_point3(*v)
            })
            .collect();
        let mut reached = 0;
        for (j, m) in posed.iter().enumerate() {
            let Some(_) = sk.parent(j) else { continue };
            let target = Vec3::from(m.translation);
            let nearest = skinned
                .iter()
                .map(|v| v.distance(target))
                .fold(f32::INFINITY, f32::min);
            assert!(
                nearest < 1e-3,
                "joint {} is {nearest} m from every vertex",
                sk.names()[j]
            );
            reached += 1;
        }
        assert!(reached >= 30, "{reached} bones");
        // Flat normals point away from the face's own bone.
        for (tri, nrm) in p
            .positions
            .chunks(3)
            .zip(p.normals.as_ref().unwrap().chunks(3))
        {
            let face = (tri[1] - tri[0]).cross(tri[2] - tri[0]);
            assert!(face.dot(nrm[0]) >= 0.0, "a face wound against its normal");
        }
    }

    #[test]
    fn a_single_point_has_no_bones() {
        let mut asset = cmu();
        asset.skeleton = rigstream_anim::Skeleton::new(
            vec!["root".into()],
            vec![rigstream_anim::NO_PARENT],
            vec![rigstream_anim::Transform::default()],
        )
        .expect("a one-joint skeleton");
        assert!(bone_mesh(&asset, 0).is_none());
    }
}
