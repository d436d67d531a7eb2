//! The joint hierarchy, its rest pose and the skins that bind meshes to it.

use glam::Mat4;

use crate::{AnimError, Transform};

/// The most joints one skeleton may have.
pub const MAX_JOINTS: usize = 1024;

/// Parent index of a root joint.
pub const NO_PARENT: u16 = u16::MAX;

/// A joint tree stored parents-first, with names and a rest pose.
///
/// Every joint's parent has a smaller index, so model-space transforms come out of one
/// forward pass. Joint indices fit in `u16` (see [`MAX_JOINTS`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Skeleton {
    names: Vec<String>,
    parents: Vec<u16>,
    /// The order forward kinematics visits joints in (see `model_soa::fk_order`).
    fk_order: Vec<u16>,
    rest: Vec<Transform>,
    morph_slots: Vec<MorphSlot>,
    morph_weight_count: usize,
}

/// A place in the skeleton that carries morph-target weights (a glTF node with a morphed mesh).
#[derive(Debug, Clone, PartialEq)]
pub struct MorphSlot {
    /// The joint (node) whose mesh the weights deform.
    pub joint: u16,
    /// Offset of this slot's weights in the flat morph-weight buffer.
    pub offset: usize,
    /// Default weights (from the glTF node or mesh), one per target.
    pub defaults: Vec<f32>,
}

impl Skeleton {
    /// Builds a skeleton from parallel arrays: names, parent indices ([`NO_PARENT`] for
    /// roots) and rest transforms.
    ///
    /// # Errors
    /// [`AnimError::TooManyJoints`], [`AnimError::LengthMismatch`], [`AnimError::ParentOrder`]
    /// or [`AnimError::NonFinite`] when the arrays do not describe a valid tree.
    pub fn new(
        names: Vec<String>,
        parents: Vec<u16>,
        rest: Vec<Transform>,
    ) -> Result<Self, AnimError> {
        if names.len() > MAX_JOINTS {
            return Err(AnimError::TooManyJoints {
                count: names.len(),
                max: MAX_JOINTS,
            });
        }
        for (what, len) in [("parents", parents.len()), ("rest pose", rest.len())] {
            if len != names.len() {
                return Err(AnimError::LengthMismatch {
                    what,
                    expected: names.len(),
                    got: len,
                });
            }
        }
        for (joint, &parent) in parents.iter().enumerate() {
            if parent != NO_PARENT && parent as usize >= joint {
                return Err(AnimError::ParentOrder {
                    joint,
                    parent: parent as usize,
                });
            }
        }
        if let Some(i) = rest.iter().position(|t| !t.is_finite()) {
            return Err(AnimError::NonFinite {
                what: format!("rest transform of joint {i} ({})", names[i]),
            });
        }
        Ok(Self {
            names,
            fk_order: crate::model_soa::fk_order(&parents),
            parents,
            rest,
            morph_slots: Vec::new(),
            morph_weight_count: 0,
        })
    }

    /// Declares the joints that carry morph weights. Each entry is a joint and its default
    /// weights; slots are laid out one after another in the flat morph-weight buffer.
    ///
    /// # Errors
    /// [`AnimError::IndexOutOfRange`] for a joint past the end, [`AnimError::NonFinite`] for a
    /// bad default weight.
    pub fn with_morph_slots(mut self, slots: Vec<(u16, Vec<f32>)>) -> Result<Self, AnimError> {
        let mut offset = 0;
        self.morph_slots.clear();
        for (joint, defaults) in slots {
            if joint as usize >= self.names.len() {
                return Err(AnimError::IndexOutOfRange {
                    what: "morph slot joint",
                    index: joint as usize,
                    len: self.names.len(),
                });
            }
            if defaults.iter().any(|w| !w.is_finite()) {
                return Err(AnimError::NonFinite {
                    what: format!("default morph weights of joint {joint}"),
                });
            }
            let n = defaults.len();
            self.morph_slots.push(MorphSlot {
                joint,
                offset,
                defaults,
            });
            offset += n;
        }
        self.morph_weight_count = offset;
        Ok(self)
    }

    /// Number of joints.
    #[inline]
    pub fn joint_count(&self) -> usize {
        self.names.len()
    }

    /// Joint names, by index.
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// Parent indices, by index ([`NO_PARENT`] for roots).
    #[inline]
    pub fn parents(&self) -> &[u16] {
        &self.parents
    }

    /// Every joint once, in the order the plane FK visits them: parents first, windows of
    /// joints in index order, by depth within a window.
    #[inline]
    pub(crate) fn fk_order(&self) -> &[u16] {
        &self.fk_order
    }

    /// The parent of one joint, or `None` for a root.
    pub fn parent(&self, joint: usize) -> Option<usize> {
        match self.parents.get(joint) {
            Some(&p) if p != NO_PARENT => Some(p as usize),
            _ => None,
        }
    }

    /// The rest pose (the transforms a joint has when no clip drives it).
    #[inline]
    pub fn rest_pose(&self) -> &[Transform] {
        &self.rest
    }

    /// Index of the joint with this name.
    pub fn find(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|n| n == name)
    }

    /// The joints that carry morph weights.
    pub fn morph_slots(&self) -> &[MorphSlot] {
        &self.morph_slots
    }

    /// Length of the flat morph-weight buffer (the sum of all slots' target counts).
    pub fn morph_weight_count(&self) -> usize {
        self.morph_weight_count
    }

    /// Default morph weights laid out as the flat buffer.
    pub fn default_morph_weights(&self) -> Vec<f32> {
        let mut out = vec![0.0; self.morph_weight_count];
        for slot in &self.morph_slots {
            out[slot.offset..slot.offset + slot.defaults.len()].copy_from_slice(&slot.defaults);
        }
        out
    }

    /// Whether `joint` is `ancestor` or lies below it.
    pub fn is_in_subtree(&self, joint: usize, ancestor: usize) -> bool {
        let mut j = joint;
        loop {
            if j == ancestor {
                return true;
            }
            match self.parent(j) {
                Some(p) => j = p,
                None => return false,
            }
        }
    }
}

/// Binds a mesh to a subset of the skeleton's joints.
#[derive(Debug, Clone, PartialEq)]
pub struct Skin {
    /// Name from the source, if any.
    pub name: Option<String>,
    /// Skeleton joint index for each skin joint (the vertex attribute `JOINTS_n` indexes this).
    pub joints: Vec<u16>,
    /// Inverse bind matrix for each skin joint (model space → joint space at bind time).
    pub inverse_bind: Vec<Mat4>,
}

impl Skin {
    /// Checks the skin against a skeleton.
    ///
    /// # Errors
    /// [`AnimError::LengthMismatch`] when joints and matrices differ in count,
    /// [`AnimError::IndexOutOfRange`] for a joint past the skeleton, [`AnimError::NonFinite`]
    /// for a bad matrix.
    pub fn validate(&self, skeleton: &Skeleton) -> Result<(), AnimError> {
        if self.joints.len() != self.inverse_bind.len() {
            return Err(AnimError::LengthMismatch {
                what: "skin inverse bind matrices",
                expected: self.joints.len(),
                got: self.inverse_bind.len(),
            });
        }
        if self.joints.len() > MAX_JOINTS {
            return Err(AnimError::TooManyJoints {
                count: self.joints.len(),
                max: MAX_JOINTS,
            });
        }
        for &j in &self.joints {
            if j as usize >= skeleton.joint_count() {
                return Err(AnimError::IndexOutOfRange {
                    what: "skin joint",
                    index: j as usize,
                    len: skeleton.joint_count(),
                });
            }
        }
        if self.inverse_bind.iter().any(|m| !m.is_finite()) {
            return Err(AnimError::NonFinite {
                what: "inverse bind matrix".into(),
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(n: usize) -> Vec<String> {
        (0..n).map(|i| format!("j{i}")).collect()
    }

    #[test]
    fn rejects_child_before_parent() {
        let err = Skeleton::new(names(2), vec![1, NO_PARENT], vec![Transform::IDENTITY; 2]);
        assert_eq!(
            err,
            Err(AnimError::ParentOrder {
                joint: 0,
                parent: 1
            })
        );
    }

    #[test]
    fn rejects_too_many_joints() {
        let n = MAX_JOINTS + 1;
        let err = Skeleton::new(names(n), vec![NO_PARENT; n], vec![Transform::IDENTITY; n]);
        assert!(matches!(err, Err(AnimError::TooManyJoints { .. })));
    }

    #[test]
    fn accepts_max_joints_chain() {
        let n = MAX_JOINTS;
        let parents = (0..n)
            .map(|i| if i == 0 { NO_PARENT } else { (i - 1) as u16 })
            .collect();
        let s = Skeleton::new(names(n), parents, vec![Transform::IDENTITY; n]).unwrap();
        assert!(s.is_in_subtree(n - 1, 0));
        assert!(!s.is_in_subtree(0, 1));
    }

    #[test]
    fn rejects_nan_rest() {
        let mut t = Transform::IDENTITY;
        t.translation.x = f32::NAN;
        let err = Skeleton::new(names(1), vec![NO_PARENT], vec![t]);
        assert!(matches!(err, Err(AnimError::NonFinite { .. })));
    }

    #[test]
    fn morph_slots_lay_out_flat_buffer() {
        let s = Skeleton::new(
            names(3),
            vec![NO_PARENT, 0, 0],
            vec![Transform::IDENTITY; 3],
        )
        .unwrap()
        .with_morph_slots(vec![(1, vec![0.5, 0.25]), (2, vec![1.0])])
        .unwrap();
        assert_eq!(s.morph_weight_count(), 3);
        assert_eq!(s.default_morph_weights(), vec![0.5, 0.25, 1.0]);
        assert_eq!(s.morph_slots()[1].offset, 2);
    }
}
