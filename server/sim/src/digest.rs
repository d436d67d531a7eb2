//! What a world's digests cover, and how they are computed.
//!
//! - [`World::digest_tick`], every tick, chained onto the digest before it (the replay
//!   check of scenarios and scenes): SHA-256 over the tick, one record per character (its
//!   id and the XXH3-64 of its state words, [`Character::state_hash`]) and every event of the
//!   tick. A character's state words are what its later ticks follow from: its world
//!   transform, its controller ([`crate::Controller`]'s layers, entries, playheads, fades,
//!   queues, commanded morph weights), its physics mode and weight, its IK goals and their
//!   ramps, while physics drives it (a physics weight above 0) its local pose, and while a
//!   live take drives it ([`crate::live`]) the take's sample count, root joint, shown pose
//!   and every number of its filter's state. Poses
//!   that animation alone computes are a function of that state, so they are not hashed
//!   every tick: 10,000 characters' poses are about 9.6 MB a tick, their state words about
//!   2.5 MB, and their records 120 KB through SHA-256.
//! - [`World::pose_digest`], on demand (a checkpoint): SHA-256 over the tick and one record
//!   per character (its id and the XXH3-64 of its local pose and morph weights, exact bits,
//!   [`Character::pose_hash`]).
//!
//! Both digests hash IEEE bit patterns in a fixed order, so they depend on neither the CPU,
//! nor the thread count, nor who watches the world.

use rayon::prelude::*;
use rigstream_anim::Transform;
use sha2::{Digest, Sha256};

use crate::world::{Character, PhysicsMode, World};

/// A character's state as 32-bit words, hashed by [`Character::state_hash`] as their
/// little-endian bytes.
#[derive(Debug, Default)]
pub struct StateWords(Vec<u32>);

impl StateWords {
    /// Appends one word.
    #[inline]
    pub fn u32(&mut self, v: u32) {
        self.0.push(v);
    }

    /// The XXH3-64 of the words' little-endian bytes.
    fn hash(&mut self) -> u64 {
        #[cfg(target_endian = "big")]
        for w in &mut self.0 {
            *w = w.to_le();
        }
        twox_hash::XxHash3_64::oneshot(bytemuck::cast_slice(&self.0))
    }

    /// The words' little-endian bytes (tests).
    #[cfg(test)]
    fn bytes(&self) -> Vec<u8> {
        self.0.iter().flat_map(|w| w.to_le_bytes()).collect()
    }

    /// Appends a float's bits.
    #[inline]
    pub fn f32(&mut self, v: f32) {
        self.u32(v.to_bits());
    }

    /// Appends a count.
    #[inline]
    pub fn len(&mut self, n: usize) {
        self.u32(n as u32);
    }

    /// Appends a ramp: an arrived one as `0, to` (its value, all that its future depends
    /// on), a moving one as `1, from, to, elapsed, duration, curve`.
    pub fn ramp(&mut self, r: &crate::ramp::Ramp) {
        if r.done() {
            self.u32(0);
            self.f32(r.to);
            return;
        }
        self.u32(1);
        for v in [r.from, r.to, r.elapsed, r.duration] {
            self.f32(v);
        }
        self.u32(r.easing as u32);
    }

    /// Appends a transform's ten floats (translation, rotation, scale).
    pub fn transform(&mut self, t: &Transform) {
        for v in t
            .translation
            .to_array()
            .into_iter()
            .chain(t.rotation.to_array())
            .chain(t.scale.to_array())
        {
            self.f32(v);
        }
    }
}

thread_local! {
    static WORDS: std::cell::RefCell<StateWords> = std::cell::RefCell::new(StateWords::default());
}

impl Character {
    /// The XXH3-64 of the character's state words (see the module docs).
    pub fn state_hash(&self) -> u64 {
        WORDS.with(|w| {
            let w = &mut *w.borrow_mut();
            w.0.clear();
            self.write_state(w);
            w.hash()
        })
    }

    fn write_state(&self, w: &mut StateWords) {
        w.u32(self.id);
        w.transform(&self.world);
        write_physics(self.physics, w);
        w.f32(self.physics_weight);
        self.controller.write_state(w);
        w.len(self.ik.len());
        for (goal, ramp) in &self.ik {
            for v in goal.target.to_array() {
                w.f32(v);
            }
            match goal.pole {
                Some(p) => p.to_array().into_iter().for_each(|v| w.f32(v)),
                None => w.u32(u32::MAX),
            }
            w.f32(goal.weight);
            w.ramp(ramp);
        }
        if let Some(l) = &self.live {
            // A live take drives the pose: its samples and filtered pose are state.
            w.u32(l.sequence as u32);
            w.u32((l.sequence >> 32) as u32);
            w.u32(l.samples as u32);
            w.u32(u32::from(l.root));
            for t in &l.pose {
                w.transform(t);
            }
            l.filter.state_bits(|b| {
                w.u32(b as u32);
                w.u32((b >> 32) as u32);
            });
        }
        if self.physics_weight != 0.0 {
            // Physics drives the pose: it is state, not a function of the controller.
            for t in &self.pose {
                w.transform(t);
            }
        }
    }
}

fn write_physics(p: PhysicsMode, w: &mut StateWords) {
    match p {
        PhysicsMode::Animated => w.u32(0),
        PhysicsMode::Ragdoll => w.u32(1),
        PhysicsMode::Partial { joint } => {
            w.u32(2);
            w.u32(u32::from(joint));
        }
        PhysicsMode::Powered { stiffness, damping } => {
            w.u32(3);
            w.f32(stiffness);
            w.f32(damping);
        }
        PhysicsMode::BlendBack { elapsed, duration } => {
            w.u32(4);
            w.f32(elapsed);
            w.f32(duration);
        }
    }
}

impl World {
    /// Each character's id and [`Character::state_hash`], in id order (computed in
    /// parallel; the same whatever the thread count).
    pub fn character_hashes(&self) -> Vec<(u32, u64)> {
        self.pool.install(|| {
            self.characters
                .par_iter()
                .map(|c| (c.id, c.state_hash()))
                .collect()
        })
    }

    /// This tick's digest chained onto `prev` (see the module docs): the replay check.
    pub fn digest_tick(&self, prev: &[u8; 32]) -> [u8; 32] {
        let mut h = Sha256::new();
        h.update(prev);
        h.update(self.tick.to_le_bytes());
        h.update(records(&self.character_hashes()));
        for e in &self.events {
            h.update(e.tick.to_le_bytes());
            h.update(e.sub_tick.to_bits().to_le_bytes());
            h.update(e.character.to_le_bytes());
            h.update([e.layer, e.kind as u8]);
            h.update(e.clip.to_le_bytes());
            h.update(e.marker.to_le_bytes());
        }
        h.finalize().into()
    }

    /// The checkpoint digest of the poses the world computed this tick (see the module
    /// docs): SHA-256 over the tick and, per character in id order, its id and
    /// [`Character::pose_hash`] (computed in parallel).
    pub fn pose_digest(&self) -> [u8; 32] {
        let hashes: Vec<(u32, u64)> = self.pool.install(|| {
            self.characters
                .par_iter()
                .map(|c| (c.id, c.pose_hash()))
                .collect()
        });
        let mut h = Sha256::new();
        h.update(self.tick.to_le_bytes());
        h.update(records(&hashes));
        h.finalize().into()
    }
}

/// `(id, hash)` pairs as 12-byte little-endian records.
fn records(hashes: &[(u32, u64)]) -> Vec<u8> {
    let mut out = Vec::with_capacity(hashes.len() * 12);
    for (id, hash) in hashes {
        out.extend_from_slice(&id.to_le_bytes());
        out.extend_from_slice(&hash.to_le_bytes());
    }
    out
}

impl Character {
    /// The XXH3-64 of the character's local pose and morph weights (exact bits, joint
    /// order).
    pub fn pose_hash(&self) -> u64 {
        WORDS.with(|w| {
            let w = &mut *w.borrow_mut();
            w.0.clear();
            for t in &self.pose {
                w.transform(t);
            }
            for v in &self.morph {
                w.f32(*v);
            }
            w.hash()
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn state_words_are_little_endian_bits_in_order() {
        let mut w = StateWords::default();
        w.u32(1);
        w.f32(-0.0);
        w.ramp(&crate::ramp::Ramp::constant(1.0));
        assert_eq!(&w.bytes()[..8], &[1, 0, 0, 0, 0, 0, 0, 0x80]);
        assert_eq!(w.bytes().len(), 8 + 2 * 4, "an arrived ramp is its value");
        assert_eq!(&w.bytes()[12..16], &1.0f32.to_bits().to_le_bytes());
        let moving = crate::ramp::Ramp::constant(0.0).retarget(1.0, 0.5, crate::Easing::Linear);
        w.ramp(&moving);
        assert_eq!(w.bytes().len(), 16 + 6 * 4, "a moving ramp is all of it");
        let bytes = w.bytes();
        assert_eq!(
            w.hash(),
            twox_hash::XxHash3_64::oneshot(&bytes),
            "the bytes hashed"
        );
    }
}
