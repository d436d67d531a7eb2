//! Shared encoding: one delta chain per character per (profile, rate divisor, joint subset)
//! in use. Each tick a chain encodes once and every subscriber on it gets the same bytes, so
//! encoding cost does not grow with the number of subscribers. Joiners (a new subscription,
//! a resync, a character entering a subscriber's interest) get the chain's keyframe, encoded
//! at most once per tick and shared too, then the chain's deltas.

use std::collections::HashMap;
use std::sync::Arc;

use rigstream_anim::{NO_PARENT, Transform};

use crate::CodecError;
use crate::encoder::{Encoder, PoseRef};
use crate::encoder_batch::{BatchScratch, encode_batch};
use crate::layout::{Channels, Layout, LayoutSpec, Profile};

/// Encoded frame bytes, shared by every subscriber of a chain (cloning is a reference count).
pub type SharedFrame = bytes::Bytes;

/// What a chain codes: profile, every n-th tick, and optionally a subset of joints.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct ChainKey {
    /// The profile.
    pub profile: Profile,
    /// Encode every `rate_divisor`-th tick (1 = every tick).
    pub rate_divisor: u32,
    /// Joints to code (sorted skeleton indices, closed under ancestors), or all.
    pub joints: Option<Arc<[u16]>>,
}

/// The skeleton-side description a character's chains are built from.
#[derive(Debug, Clone)]
pub struct ChainSource {
    /// Joint parents (parents first).
    pub parents: Vec<u16>,
    /// Rest pose.
    pub rest: Vec<Transform>,
    /// Coded channels per joint.
    pub channels: Vec<Channels>,
    /// Coded channels of the world transform.
    pub world: Channels,
    /// Default morph weights.
    pub morph_defaults: Vec<f32>,
    /// Whether the physics weight is coded.
    pub physics: bool,
}

/// A hash of `layout`'s bytes ([`Chain::layout_hash`]).
fn layout_hash(layout: &Layout) -> u64 {
    use std::hash::{Hash, Hasher};
    let mut bytes = Vec::new();
    layout.write(&mut bytes);
    let mut h = std::collections::hash_map::DefaultHasher::new();
    bytes.hash(&mut h);
    h.finish()
}

impl ChainSource {
    /// The layout inputs this source describes.
    fn spec(&self) -> LayoutSpec<'_> {
        LayoutSpec {
            parents: &self.parents,
            rest: &self.rest,
            channels: &self.channels,
            world: self.world,
            morph_defaults: &self.morph_defaults,
            physics: self.physics,
        }
    }

    /// The smallest ancestor-closed set containing `joints`, sorted (what a chain needs so
    /// that local transforms keep their meaning).
    ///
    /// # Errors
    /// [`CodecError::PoseMismatch`] for a joint past the skeleton.
    pub fn close_subset(&self, joints: &[u16]) -> Result<Arc<[u16]>, CodecError> {
        let mut keep = vec![false; self.parents.len()];
        for &j in joints {
            let mut k = j as usize;
            if k >= keep.len() {
                return Err(CodecError::PoseMismatch(format!(
                    "joint {j} is not in the skeleton"
                )));
            }
            while !keep[k] {
                keep[k] = true;
                match self.parents[k] {
                    NO_PARENT => break,
                    p => k = p as usize,
                }
            }
        }
        Ok(keep
            .iter()
            .enumerate()
            .filter(|(_, k)| **k)
            .map(|(i, _)| i as u16)
            .collect())
    }
}

/// One chain: its layout, encoder, latest frame and shared keyframe.
#[derive(Debug)]
pub struct Chain {
    /// The key.
    pub key: ChainKey,
    /// The layout subscribers decode with.
    pub layout: Arc<Layout>,
    /// Skeleton joint of each layout joint.
    pub joint_map: Vec<u16>,
    /// What the layout is built from (the chain's joints only).
    source: ChainSource,
    encoder: Encoder,
    /// A hash of the layout's bytes: chains with equal layouts (characters of one rig on
    /// one key) have equal hashes, which is how [`encode_chains`] callers group them.
    layout_hash: u64,
    latest: Option<(u64, SharedFrame)>,
    keyframe: Option<(u64, SharedFrame)>,
    scratch: Vec<Transform>,
    /// Frames encoded so far (one per coded tick, whatever the subscriber count).
    pub frames_encoded: u64,
    /// Keyframes serialised for joiners so far.
    pub keyframes_encoded: u64,
    /// Subscribers holding the chain ([`CharacterChains::retain`] / [`CharacterChains::release`]).
    users: usize,
}

impl Chain {
    /// The latest frame: (tick, bytes).
    pub fn latest(&self) -> Option<(u64, SharedFrame)> {
        self.latest.clone()
    }

    /// A hash of the layout: chains to batch together have equal ones (sort by it before
    /// [`encode_chains`]; equal hashes of unequal layouts are still encoded apart).
    pub fn layout_hash(&self) -> u64 {
        self.layout_hash
    }

    /// Before the chain's first frame, when the world's scale is coded and `pose` places the
    /// character at another scale than the layout's: rebuilds the layout for that scale
    /// ([`Layout::build_for_world_scale`]), so the precision is chosen in metres of world
    /// space. Subscribers get the layout after the first frame (with the keyframe they
    /// start from), so none holds the old one. Later frames keep the layout: it holds the
    /// bound at any smaller scale; a scale grown past it leaves the bound to the encoder's
    /// refinements.
    fn fit_world_scale(&mut self, pose: &PoseRef<'_>) -> Result<(), CodecError> {
        let scale = pose.world.scale;
        if self.encoder.tick().is_some()
            || !self.source.world.scale
            || scale == self.layout.nodes[0].default.scale
            || !scale.is_finite()
            || scale.cmpeq(rigstream_anim::glam::Vec3::ZERO).any()
        {
            // A scale the layout cannot be built for is the encoder's to refuse.
            return Ok(());
        }
        let layout = Arc::new(Layout::build_for_world_scale(
            &self.source.spec(),
            self.key.profile,
            scale,
        )?);
        self.layout_hash = layout_hash(&layout);
        self.encoder = Encoder::new(layout.clone());
        self.layout = layout;
        Ok(())
    }

    /// Copies the chain's joints of `pose` into its scratch (and fits the layout to the
    /// pose's world scale before the first frame, [`Chain::fit_world_scale`]).
    fn take_subset(&mut self, pose: &PoseRef<'_>) -> Result<(), CodecError> {
        self.fit_world_scale(pose)?;
        for (o, &j) in self.scratch.iter_mut().zip(&self.joint_map) {
            *o = pose
                .local
                .get(j as usize)
                .copied()
                .ok_or_else(|| CodecError::PoseMismatch(format!("pose has no joint {j}")))?;
        }
        Ok(())
    }

    /// Encodes `pose` (every skeleton joint; the chain takes its subset) at `tick`.
    fn encode(&mut self, tick: u64, pose: &PoseRef<'_>) -> Result<(), CodecError> {
        self.take_subset(pose)?;
        let sub = PoseRef {
            local: &self.scratch,
            ..*pose
        };
        let mut out = Vec::new();
        self.encoder.encode(tick, &sub, &mut out)?;
        self.latest = Some((tick, out.into()));
        self.frames_encoded += 1;
        Ok(())
    }

    /// What a subscriber joining now starts from: a keyframe of the chain's state at its
    /// latest tick (serialised once per tick, then shared).
    ///
    /// # Errors
    /// [`CodecError::PoseMismatch`] before the chain's first frame.
    pub fn join(&mut self) -> Result<(u64, SharedFrame), CodecError> {
        let tick = self.encoder.tick().ok_or_else(|| {
            CodecError::PoseMismatch("the chain has not encoded a frame yet".into())
        })?;
        if let Some((t, k)) = &self.keyframe
            && *t == tick
        {
            return Ok((tick, k.clone()));
        }
        let mut out = Vec::new();
        self.encoder.keyframe(&mut out)?;
        let k: SharedFrame = out.into();
        self.keyframe = Some((tick, k.clone()));
        self.keyframes_encoded += 1;
        Ok((tick, k))
    }
}

/// All chains of one character.
#[derive(Debug)]
pub struct CharacterChains {
    source: ChainSource,
    chains: HashMap<ChainKey, Chain>,
}

impl CharacterChains {
    /// No chains yet; they are made when first asked for.
    pub fn new(source: ChainSource) -> Self {
        Self {
            source,
            chains: HashMap::new(),
        }
    }

    /// The chain for `key`, created (with its layout) if no subscriber used it before.
    ///
    /// # Errors
    /// [`CodecError`] from building the layout, or a rate divisor of 0.
    pub fn chain(&mut self, key: &ChainKey) -> Result<&mut Chain, CodecError> {
        if !self.chains.contains_key(key) {
            if key.rate_divisor == 0 {
                return Err(CodecError::PoseMismatch(
                    "rate divisor must be at least 1".into(),
                ));
            }
            let s = &self.source;
            let joint_map: Vec<u16> = match &key.joints {
                Some(j) => s.close_subset(j)?.to_vec(),
                None => (0..s.parents.len() as u16).collect(),
            };
            let index_of = |j: u16| joint_map.binary_search(&j).ok().map(|i| i as u16);
            let parents: Vec<u16> = joint_map
                .iter()
                .map(|&j| match s.parents[j as usize] {
                    NO_PARENT => NO_PARENT,
                    p => index_of(p).unwrap_or(NO_PARENT),
                })
                .collect();
            let rest: Vec<Transform> = joint_map.iter().map(|&j| s.rest[j as usize]).collect();
            let channels: Vec<Channels> =
                joint_map.iter().map(|&j| s.channels[j as usize]).collect();
            let source = ChainSource {
                parents,
                rest: rest.clone(),
                channels,
                world: s.world,
                morph_defaults: s.morph_defaults.clone(),
                physics: s.physics,
            };
            let layout = Arc::new(Layout::build(&source.spec(), key.profile)?);
            let chain = Chain {
                key: key.clone(),
                encoder: Encoder::new(layout.clone()),
                layout_hash: layout_hash(&layout),
                layout,
                source,
                scratch: rest,
                joint_map,
                latest: None,
                keyframe: None,
                frames_encoded: 0,
                keyframes_encoded: 0,
                users: 0,
            };
            self.chains.insert(key.clone(), chain);
        }
        Ok(self.chains.get_mut(key).expect("inserted above"))
    }

    /// The chain for `key`, if one exists (one lookup; [`CharacterChains::chain`] creates).
    pub fn get_mut(&mut self, key: &ChainKey) -> Option<&mut Chain> {
        self.chains.get_mut(key)
    }

    /// The chain for `key`, if one exists, to read.
    pub fn get(&self, key: &ChainKey) -> Option<&Chain> {
        self.chains.get(key)
    }

    /// The chain for `key`, created if needed, with one more user: each subscriber that
    /// streams a character on `key` holds it once, and [`CharacterChains::release`] gives
    /// it back.
    ///
    /// # Errors
    /// As [`CharacterChains::chain`]; a chain that cannot be built gains no user.
    pub fn retain(&mut self, key: &ChainKey) -> Result<&mut Chain, CodecError> {
        let chain = self.chain(key)?;
        chain.users += 1;
        Ok(chain)
    }

    /// Gives back one user of `key`'s chain; the chain is dropped with its last user.
    /// Returns whether it was dropped (a key nobody retained is ignored).
    pub fn release(&mut self, key: &ChainKey) -> bool {
        let Some(chain) = self.chains.get_mut(key) else {
            return false;
        };
        chain.users = chain.users.saturating_sub(1);
        if chain.users == 0 {
            self.chains.remove(key);
            return true;
        }
        false
    }

    /// The chains in use.
    pub fn len(&self) -> usize {
        self.chains.len()
    }

    /// Whether no chain is in use.
    pub fn is_empty(&self) -> bool {
        self.chains.is_empty()
    }

    /// Encodes `pose` at `tick` for the chains that have no frame yet (made while the scene
    /// is paused, so a joiner has something to start from).
    ///
    /// # Errors
    /// As [`CharacterChains::encode_tick`].
    pub fn encode_missing(&mut self, tick: u64, pose: &PoseRef<'_>) -> Result<(), CodecError> {
        for chain in self.chains.values_mut() {
            if chain.latest.is_none() {
                chain.encode(tick, pose)?;
            }
        }
        Ok(())
    }

    /// The chains whose rate divisor divides `tick` (what [`CharacterChains::encode_tick`]
    /// encodes), for callers that batch chains of many characters with [`encode_chains`].
    pub fn due(&mut self, tick: u64) -> impl Iterator<Item = &mut Chain> {
        self.chains
            .values_mut()
            .filter(move |c| tick.is_multiple_of(u64::from(c.key.rate_divisor)))
    }

    /// Encodes `pose` at `tick` once for every chain whose rate divisor divides the tick.
    ///
    /// # Errors
    /// The first chain's [`CodecError`]; chains are encoded in no particular order and one
    /// that fails keeps its previous frame.
    pub fn encode_tick(&mut self, tick: u64, pose: &PoseRef<'_>) -> Result<(), CodecError> {
        for chain in self.chains.values_mut() {
            if tick.is_multiple_of(u64::from(chain.key.rate_divisor)) {
                chain.encode(tick, pose)?;
            }
        }
        Ok(())
    }
}

/// Encodes `work[i].1` at `tick` on chain `work[i].0` for every `i`, with the batched encoder
/// ([`encode_batch`]): runs of chains with equal layouts (sort `work` by
/// [`Chain::layout_hash`]) are quantised 16 at a time on vector lanes. Returns each chain's
/// result in order; a chain that fails keeps its previous frame.
pub fn encode_chains(
    work: &mut [(&mut Chain, PoseRef<'_>)],
    tick: u64,
    scratch: &mut BatchScratch,
) -> Vec<Result<(), CodecError>> {
    let mut results: Vec<Result<(), CodecError>> = work
        .iter_mut()
        .map(|(chain, pose)| chain.take_subset(pose))
        .collect();
    let lanes: Vec<usize> = (0..work.len()).filter(|&i| results[i].is_ok()).collect();
    let mut outs = vec![Vec::new(); lanes.len()];
    let mut coded = Vec::with_capacity(lanes.len());
    {
        let mut encoders = Vec::with_capacity(lanes.len());
        let mut poses = Vec::with_capacity(lanes.len());
        for (i, (chain, pose)) in work.iter_mut().enumerate() {
            if results[i].is_ok() {
                let Chain {
                    encoder, scratch, ..
                } = &mut **chain;
                encoders.push(encoder);
                poses.push(PoseRef {
                    local: scratch.as_slice(),
                    ..*pose
                });
            }
        }
        encode_batch(&mut encoders, scratch, tick, &poses, &mut outs, &mut coded);
    }
    for ((&i, out), r) in lanes.iter().zip(outs).zip(coded) {
        match r {
            Ok(_) => {
                let chain = &mut work[i].0;
                chain.latest = Some((tick, out.into()));
                chain.frames_encoded += 1;
            }
            Err(e) => results[i] = Err(e),
        }
    }
    results
}
