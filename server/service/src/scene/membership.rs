//! Which characters each subscriber streams, and the codec chains they hold.
//!
//! A subscriber's members follow its filter every tick it is due. A member holds its
//! character's chain for the subscriber's [`ChainKey`] in the [`ChainTable`]; the chain is
//! dropped with the last member that held it.

use std::collections::{BTreeSet, HashMap};

use rigstream_codec::{ChainKey, CharacterChains};
use rigstream_sim::World;

use super::assets::AssetTable;
use super::subscriber::{Filter, Sub};

/// The codec chains of a scene's watched characters.
#[derive(Debug, Default)]
pub(super) struct ChainTable {
    chains: HashMap<u32, CharacterChains>,
    /// Bumped whenever a character gains its first chain or loses its last: the watched set
    /// changed ([`ChainTable::watched`]).
    version: u64,
}

impl ChainTable {
    /// Character `id`'s chains.
    pub fn get_mut(&mut self, id: u32) -> Option<&mut CharacterChains> {
        self.chains.get_mut(&id)
    }

    /// Character `id`'s chains, to read (frames built in parallel).
    pub fn get(&self, id: u32) -> Option<&CharacterChains> {
        self.chains.get(&id)
    }

    /// Every watched character's chains.
    pub fn iter_mut(&mut self) -> impl Iterator<Item = (&u32, &mut CharacterChains)> {
        self.chains.iter_mut()
    }

    /// Gives back one member's hold on `(id, key)`; a character left without chains is
    /// dropped.
    pub fn release(&mut self, id: u32, key: &ChainKey) {
        if let Some(c) = self.chains.get_mut(&id) {
            c.release(key);
            if c.is_empty() {
                self.chains.remove(&id);
                self.version += 1;
            }
        }
    }

    /// Drops every chain (the world was rebuilt: every subscriber starts over).
    pub fn clear(&mut self) {
        self.chains.clear();
        self.version += 1;
    }

    /// The characters some subscriber watches (those with a chain), and the table's version
    /// (it changes when that set does).
    pub fn watched(&self) -> (Vec<u32>, u64) {
        (self.chains.keys().copied().collect(), self.version)
    }

    /// The table's version (see [`ChainTable::watched`]).
    pub fn version(&self) -> u64 {
        self.version
    }

    /// The number of characters with chains.
    #[cfg(test)]
    pub fn len(&self) -> usize {
        self.chains.len()
    }
}

/// The characters `filter` selects now, in the order they enter.
fn desired(filter: &Filter, world: &World) -> Vec<u32> {
    match filter {
        // A list of ids is looked up (O(k log n)), not matched against every character.
        Filter::Ids(ids) => ids
            .iter()
            .copied()
            .filter(|&id| world.character(id).is_some())
            .collect(),
        filter => world
            .characters()
            .iter()
            .filter(|c| match filter {
                Filter::Sphere(center, r) => c.world.translation.distance(*center) <= *r,
                _ => true,
            })
            .map(|c| c.id)
            .collect(),
    }
}

/// Brings `sub`'s members up to date with its filter: characters leaving are released and
/// listed as removed, characters entering get their chain (and are fresh). A new world epoch
/// removes every member first (the caller cleared the chains with it).
pub(super) fn update(
    sub: &mut Sub,
    world: &World,
    epoch: u64,
    assets: &AssetTable,
    chains: &mut ChainTable,
) {
    let st = &mut sub.state;
    if st.epoch != epoch {
        st.epoch = epoch;
        st.removed
            .extend(st.members.keys().map(|&id| u64::from(id)));
        st.clear_members();
        st.fresh.clear();
        // The rebuilt world's asset table may give ids to other assets.
        st.skeletons.clear();
    }
    if sub.viewer.is_some() {
        follow_viewer(sub, world, assets, chains);
        return;
    }
    let desired = desired(&sub.options.filter, world);
    if desired.len() == st.members.len() && desired.iter().all(|id| st.members.contains_key(id)) {
        return;
    }
    let desired_set: BTreeSet<u32> = desired.iter().copied().collect();
    let gone: Vec<u32> = st
        .members
        .keys()
        .filter(|id| !desired_set.contains(id))
        .copied()
        .collect();
    for id in gone {
        if let Some(key) = st.remove_member(id) {
            chains.release(id, &key);
        }
        st.fresh.remove(&id);
        st.removed.push(u64::from(id));
    }
    for id in desired {
        if st.members.contains_key(&id) {
            continue;
        }
        let Some(c) = world.character(id) else {
            continue;
        };
        let Some(entry) = assets.entry(&c.asset) else {
            continue;
        };
        let key = sub.options.chain_key(&c.asset);
        let character = chains.chains.entry(id).or_insert_with(|| {
            chains.version += 1;
            CharacterChains::new(entry.source.clone())
        });
        if character.retain(&key).is_err() {
            continue;
        }
        st.add_member(id, key);
        st.fresh.insert(id);
    }
}

/// A viewer's members follow what its last refresh chose (`super::viewers`): characters
/// leaving (or gone from the world) are released and listed as removed; a member whose
/// tier changed moves to its new chain and is fresh again (it gets `CharacterAdded` with
/// the new chain's layout and a keyframe, which replace what the client held for that id);
/// characters entering get their chain and are fresh.
fn follow_viewer(sub: &mut Sub, world: &World, assets: &AssetTable, chains: &mut ChainTable) {
    let Some(v) = sub.viewer.as_ref() else {
        return;
    };
    let st = &mut sub.state;
    let stale: Vec<(u32, bool)> = st
        .members
        .iter()
        .filter_map(|(id, key)| match v.desired.get(id) {
            Some(k) if k == key && world.character(*id).is_some() => None,
            Some(_) if world.character(*id).is_some() => Some((*id, false)),
            _ => Some((*id, true)),
        })
        .collect();
    for (id, gone) in stale {
        if let Some(key) = st.remove_member(id) {
            chains.release(id, &key);
        }
        st.fresh.remove(&id);
        if gone {
            st.removed.push(u64::from(id));
        }
    }
    for (&id, key) in &v.desired {
        if st.members.contains_key(&id) {
            continue;
        }
        let Some(c) = world.character(id) else {
            continue;
        };
        let Some(entry) = assets.entry(&c.asset) else {
            continue;
        };
        let character = chains.chains.entry(id).or_insert_with(|| {
            chains.version += 1;
            CharacterChains::new(entry.source.clone())
        });
        if character.retain(key).is_err() {
            continue;
        }
        st.add_member(id, key.clone());
        st.fresh.insert(id);
    }
}

/// Releases every chain `sub`'s members hold (the subscriber is gone).
pub(super) fn release_all(sub: Sub, chains: &mut ChainTable) {
    sub.gauge.dec();
    for (id, key) in sub.state.members {
        chains.release(id, &key);
    }
}
