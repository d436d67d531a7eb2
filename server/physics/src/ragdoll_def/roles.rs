//! The roles stage: which joints lead a body and what part of the body each is, from the
//! joint tree's structure and names (the humanoid profile), generic bodies for what it does
//! not recognise.

use super::Builder;
use crate::profile::{Role, Side, side_of};

impl Builder<'_> {
    /// The pelvis is the end of the single-child chain from the root when it branches three
    /// ways or more (else the root); the humanoid roles hang off it, generic bodies where the
    /// rig is not humanoid.
    pub(super) fn assign_roles(&mut self) {
        let root = self.rig.root;
        let mut pelvis = root;
        while self.rig.cands(pelvis).len() == 1 {
            pelvis = self.rig.cands(pelvis)[0];
        }
        if self.rig.cands(pelvis).len() < 3 {
            pelvis = root;
        }
        self.pelvis = pelvis;
        self.lead[pelvis] = Some((Role::Pelvis, None));
        let kids = self.rig.cands(pelvis);
        if pelvis != root || kids.len() >= 3 {
            self.humanoid = self.humanoid_roles(&kids);
        }
        if !self.humanoid {
            for k in kids {
                self.generic(k);
            }
        }
    }

    /// Legs (the pelvis's two lowest subtrees reaching 15 % of the rig's size below it), the
    /// spine (the highest other subtree), then the chest's head and arms; false (nothing
    /// assigned) when the pelvis lacks two legs or a spine.
    fn humanoid_roles(&mut self, kids: &[usize]) -> bool {
        let rig = &self.rig;
        let below = rig.pos[self.pelvis].y - 0.15 * rig.extent;
        let mut legs: Vec<usize> = kids
            .iter()
            .copied()
            .filter(|&k| rig.min_y[k] < below)
            .collect();
        legs.sort_by(|a, b| rig.min_y[*a].total_cmp(&rig.min_y[*b]));
        legs.truncate(2);
        let spine = kids
            .iter()
            .copied()
            .filter(|k| !legs.contains(k))
            .max_by(|a, b| rig.max_y[*a].total_cmp(&rig.max_y[*b]));
        let (2, Some(spine)) = (legs.len(), spine) else {
            return false;
        };
        for &leg in &legs {
            if let Some(t) = self.limb(leg, [Role::Thigh, Role::Shin, Role::Foot]) {
                self.thighs.push((t, self.chain_side(leg)));
            }
        }
        let chest = self.spine_to_chest(spine);
        self.head_and_arms(chest);
        for &k in kids {
            if k != spine && !legs.contains(&k) {
                self.generic(k);
            }
        }
        true
    }

    /// The spine's single-child chain up to its branching, the chest; the chain's first
    /// joint leads the spine body when the chain has two joints or more. Returns the chest.
    fn spine_to_chest(&mut self, spine: usize) -> usize {
        let mut chain = vec![spine];
        let mut s = spine;
        while self.rig.cands(s).len() == 1 {
            s = self.rig.cands(s)[0];
            chain.push(s);
        }
        if chain.len() >= 2 {
            self.lead[chain[0]] = Some((Role::Spine, None));
        }
        self.lead[s] = Some((Role::Chest, None));
        s
    }

    /// The chest's highest child is the head; its other children are arms where they are
    /// limbs, generic bodies where not.
    fn head_and_arms(&mut self, chest: usize) {
        let kids = self.rig.cands(chest);
        let max_y = &self.rig.max_y;
        let neck = kids
            .iter()
            .copied()
            .max_by(|a, b| max_y[*a].total_cmp(&max_y[*b]));
        if let Some(neck) = neck {
            self.lead[neck] = Some((Role::Head, None));
        }
        for k in kids {
            if Some(k) == neck {
                continue;
            }
            if self.rig.size[k] < 3
                || self
                    .limb(k, [Role::UpperArm, Role::Forearm, Role::Hand])
                    .is_none()
            {
                self.generic(k);
            }
        }
    }

    /// A limb from `start` down its largest subtrees: `roles` (upper limb, lower limb,
    /// extremity) go to the two long consecutive bones and the one after. Returns the upper
    /// limb's joint, None for a chain under three joints.
    fn limb(&mut self, start: usize, roles: [Role; 3]) -> Option<usize> {
        let mut chain = vec![start];
        let mut j = start;
        while let Some(c) = self
            .rig
            .cands(j)
            .into_iter()
            .max_by_key(|&c| self.rig.size[c])
        {
            chain.push(c);
            j = c;
        }
        if chain.len() < 3 {
            return None;
        }
        let first = self.limb_start(&chain);
        let side = self.chain_side(start);
        for (k, role) in roles.iter().enumerate() {
            if let Some(&j) = chain.get(first + k) {
                self.lead[j] = Some((*role, side));
            }
        }
        Some(chain[first])
    }

    /// Where the upper limb starts in a limb chain. Names first: clavicles and hip bones lead
    /// into the limb and join the torso. Else the pair whose shorter bone is longest: a
    /// clavicle or hip bone is short beside the upper limb, a hand or foot short beside the
    /// lower limb.
    fn limb_start(&self, chain: &[usize]) -> usize {
        let names = self.skeleton.names();
        let pre = chain
            .iter()
            .enumerate()
            .take_while(|&(k, &j)| {
                is_pre_limb(&names[j], chain.get(k + 1).map(|&c| names[c].as_str()))
            })
            .count();
        if pre > 0 && chain.len() >= pre + 2 {
            return pre;
        }
        let pos = &self.rig.pos;
        let len = |i: usize| (pos[chain[i + 1]] - pos[chain[i]]).length();
        let mut best = 0;
        let mut best_len = -1.0;
        for i in 0..chain.len() - 2 {
            let l = len(i).min(len(i + 1));
            if l > best_len {
                (best, best_len) = (i, l);
            }
        }
        best
    }

    /// The side of the first joint named for one in the subtree of `start`.
    fn chain_side(&self, start: usize) -> Option<Side> {
        (start..self.skeleton.joint_count())
            .filter(|&j| self.skeleton.is_in_subtree(j, start))
            .find_map(|j| side_of(&self.skeleton.names()[j]))
    }

    /// Generic bodies for a chain: its start, then every joint whose bone is at least 5 % of
    /// the rig's size.
    fn generic(&mut self, start: usize) {
        let (pos, extent) = (&self.rig.pos, self.rig.extent);
        let mut stack = vec![start];
        while let Some(j) = stack.pop() {
            let kids = self.rig.cands(j);
            let bone = kids
                .iter()
                .map(|&c| (pos[c] - pos[j]).length())
                .fold(0.0f32, f32::max);
            if self.lead[j].is_none() && (j == start || bone >= 0.05 * extent) {
                self.lead[j] = Some((Role::Other, None));
            }
            stack.extend(kids);
        }
    }
}

/// Whether a limb chain's joint is a clavicle or hip bone by its name (`LeftCollar`,
/// `clavicle_l`, `lCollar`, CMU's `LHipJoint`, Daz's `rButtock`, or a `…Shoulder` followed by
/// an `…Arm`, as in Mixamo and CMU Motionbuilder rigs).
fn is_pre_limb(name: &str, next: Option<&str>) -> bool {
    let n = name.to_ascii_lowercase();
    if ["collar", "clavicle", "clav", "hipjoint", "buttock"]
        .iter()
        .any(|k| n.contains(k))
    {
        return true;
    }
    let next = next.map(str::to_ascii_lowercase).unwrap_or_default();
    n.contains("shoulder") && next.contains("arm") && !next.contains("fore")
}
