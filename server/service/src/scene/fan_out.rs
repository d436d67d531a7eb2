//! Each tick's publication: events buffered for the subscribers that want them, membership,
//! one encode per due chain (equal layouts batched on vector lanes), and the fan-out of each
//! subscriber's frame through its bounded queue.

use std::sync::atomic::Ordering;

use prost::Message;
use rayon::prelude::*;
use rigstream_codec::{ChainKey, PoseRef};
use rigstream_proto::v1 as pb;
use rigstream_sim::{NO_CLIP, World};

use super::actor::Actor;
use super::assets::AssetTable;
use super::handle::{Batch, close_code};
use super::membership::{self, ChainTable};
use super::subscriber::{Filter, Sub};
use crate::convert;

/// Events a subscriber keeps for its next frame, at most.
const MAX_BUFFERED_EVENTS: usize = 10_000;

impl Actor {
    /// Publishes tick `tick` to every subscriber.
    pub(super) fn publish(&mut self, tick: u64) {
        self.drop_closed_subscribers();
        if self.subs.is_empty() {
            return;
        }
        self.buffer_events();
        // Membership first: chains are made before this tick's encode.
        for si in 0..self.subs.len() {
            if tick.is_multiple_of(u64::from(self.subs[si].options.rate)) {
                self.update_members(si);
            }
        }
        self.encode_due_chains(tick);
        self.fan_out(tick, false);
    }

    /// Brings subscriber `si`'s members up to date with its filter ([`membership::update`]).
    fn update_members(&mut self, si: usize) {
        membership::update(
            &mut self.subs[si],
            &self.sim.runner.scenario.world,
            self.sim.epoch,
            &self.sim.assets,
            &mut self.chains,
        );
    }

    /// Forgets subscribers whose transport went away.
    fn drop_closed_subscribers(&mut self) {
        let mut i = 0;
        while i < self.subs.len() {
            if self.subs[i].tx.is_closed() {
                let s = self.subs.swap_remove(i);
                membership::release_all(s, &mut self.chains);
            } else {
                i += 1;
            }
        }
    }

    /// This tick's events, for subscribers that want them, kept until their next frame.
    fn buffer_events(&mut self) {
        let world = &self.sim.runner.scenario.world;
        for s in &mut self.subs {
            if !s.options.events {
                continue;
            }
            for e in world.events() {
                if s.state.event_buf.len() >= MAX_BUFFERED_EVENTS {
                    break;
                }
                if !s.state.members.contains_key(&e.character)
                    && !matches!(&s.options.filter, Filter::All)
                {
                    continue;
                }
                s.state.event_buf.push(wire_event(world, e));
            }
        }
    }

    /// Encodes once per due chain. Chains of equal layouts (characters of one rig on one key)
    /// are sorted together and encoded 16 at a time on vector lanes; batches run in
    /// parallel. A chain's bytes do not depend on which others share its batch.
    fn encode_due_chains(&mut self, tick: u64) {
        let world = &self.sim.runner.scenario.world;
        let mut due: Vec<(u64, u32, &mut rigstream_codec::Chain, PoseRef<'_>)> = Vec::new();
        for (id, chains) in self.chains.iter_mut() {
            let Some(c) = world.character(*id) else {
                continue;
            };
            let pose = pose_of(c);
            for chain in chains.due(tick) {
                due.push((chain.layout_hash(), *id, chain, pose));
            }
        }
        due.sort_by_key(|d| (d.0, d.1));
        let (ids, mut work): (Vec<u32>, Vec<_>) = due
            .into_iter()
            .map(|(_, id, chain, pose)| (id, (chain, pose)))
            .unzip();
        let failed: Vec<(u32, String)> = work
            .par_chunks_mut(rigstream_codec::encoder_batch::BATCH)
            .zip(ids.par_chunks(rigstream_codec::encoder_batch::BATCH))
            .map_init(
                rigstream_codec::BatchScratch::default,
                |scratch, (chunk, ids)| {
                    rigstream_codec::encode_chains(chunk, tick, scratch)
                        .into_iter()
                        .zip(ids)
                        .filter_map(|(r, id)| r.err().map(|e| (*id, e.to_string())))
                        .collect::<Vec<_>>()
                },
            )
            .flatten()
            .collect();
        for (id, e) in failed {
            tracing::error!(scene = %self.id, character = id, "encode failed: {e}");
        }
    }

    /// A subscriber that joins a paused scene gets the current tick's keyframes at once
    /// (no tick would send it anything until the scene runs again).
    pub(super) fn join_paused(&mut self) {
        let Some(si) = self.subs.len().checked_sub(1) else {
            return;
        };
        let tick = self.sim.tick();
        self.update_members(si);
        let world = &self.sim.runner.scenario.world;
        let sub = &mut self.subs[si];
        for id in sub.state.members.keys() {
            let (Some(c), Some(chains)) = (world.character(*id), self.chains.get_mut(*id)) else {
                continue;
            };
            if let Err(e) = chains.encode_missing(tick, &pose_of(c)) {
                tracing::error!(scene = %self.id, character = id, "encode failed: {e}");
            }
        }
        sub.state.behind_since = Some(tick);
        self.fan_out(tick, true);
    }

    /// Sends each due subscriber its frame for `tick`. With `catch_up`, only subscribers
    /// that fell behind get one: a resync at their chain's latest tick (used while paused,
    /// when no further tick would resync them).
    pub(super) fn fan_out(&mut self, now: u64, catch_up: bool) {
        let world = &self.sim.runner.scenario.world;
        let hz = world.tick_hz();
        let max_behind = (f64::from(self.limits.max_behind_s) * f64::from(hz)) as u64;
        let frames = FrameBuilder {
            scene_id: &self.id,
            hz,
            world,
            assets: &self.sim.assets,
            max_frame_bytes: self.limits.max_frame_bytes,
        };
        let mut closed = Vec::new();
        let mut to_release = Vec::new();
        for (si, s) in self.subs.iter_mut().enumerate() {
            let rate = u64::from(s.options.rate);
            let tick = if catch_up { now - now % rate } else { now };
            if !tick.is_multiple_of(rate) || (catch_up && s.state.behind_since.is_none()) {
                continue;
            }
            if s.tx.capacity() == 0 {
                if !catch_up {
                    self.metrics.frames_dropped.inc();
                    if fell_behind(s, tick, max_behind, self.limits.max_behind_s) {
                        closed.push(si);
                    }
                }
                continue;
            }
            let resync = s.state.behind_since.take().is_some()
                || s.control.resync.swap(false, Ordering::Relaxed);
            if resync {
                self.metrics.resyncs.inc();
            }
            let (batch, deferred) = frames.build(s, &mut self.chains, tick, resync);
            to_release.extend(deferred);
            if s.tx.try_send(batch).is_ok() {
                self.metrics.frames_sent.inc();
            }
        }
        for (id, key) in to_release {
            self.chains.release(id, &key);
        }
        for si in closed.into_iter().rev() {
            let s = self.subs.swap_remove(si);
            self.metrics.count_close("fell_behind");
            membership::release_all(s, &mut self.chains);
        }
    }
}

/// Counts a frame `s` missed because its queue is full; true once it has stayed behind
/// longer than `max_behind` ticks (its close reason is then set).
fn fell_behind(s: &mut Sub, tick: u64, max_behind: u64, max_behind_s: f32) -> bool {
    s.state.skipped += 1;
    let since = *s.state.behind_since.get_or_insert(tick);
    // A seek back can leave `since` past the tick: that subscriber is not behind yet.
    if tick.saturating_sub(since) <= max_behind {
        return false;
    }
    s.control.set_close(
        close_code::FELL_BEHIND,
        &format!(
            "the subscriber read too slowly and stayed behind for {max_behind_s} s; reconnect"
        ),
    );
    true
}

/// What a subscriber's frame is assembled from.
struct FrameBuilder<'a> {
    scene_id: &'a str,
    hz: u32,
    world: &'a World,
    assets: &'a AssetTable,
    /// Past this many bytes in one frame, characters joining wait for a later frame.
    max_frame_bytes: usize,
}

impl FrameBuilder<'_> {
    /// `s`'s messages for `tick`: `CharacterAdded` for fresh members, then the frame with a
    /// keyframe for fresh members (all members on `resync`) and the latest delta for the
    /// rest. Fresh members past the frame's byte budget leave the membership and are
    /// returned for release (they rejoin on a later tick).
    fn build(
        &self,
        s: &mut Sub,
        chains: &mut ChainTable,
        tick: u64,
        resync: bool,
    ) -> (Batch, Vec<(u32, ChainKey)>) {
        let st = &mut s.state;
        let mut out: Batch = Vec::new();
        let mut frame = pb::Frame {
            scene_id: self.scene_id.to_owned(),
            tick,
            sim_time_s: tick as f64 / f64::from(self.hz),
            server_time_unix_ns: now_unix_ns(),
            characters: Vec::with_capacity(st.members.len()),
            events: std::mem::take(&mut st.event_buf),
            removed_characters: std::mem::take(&mut st.removed),
            skipped_ticks: std::mem::take(&mut st.skipped),
        };
        let mut bytes = 0usize;
        let mut deferred = Vec::new();
        for (&id, key) in &st.members {
            let Some(chain) = chains.get_mut(id).and_then(|c| c.get_mut(key)) else {
                continue;
            };
            let fresh = st.fresh.contains(&id);
            let payload = if fresh || resync {
                if fresh {
                    if bytes > self.max_frame_bytes {
                        deferred.push(id);
                        continue;
                    }
                    let Some(added) = self.character_added(id, key, chain) else {
                        continue;
                    };
                    bytes += added.skeleton.as_ref().map_or(0, Message::encoded_len);
                    out.push(pb::ServerMessage {
                        message: Some(pb::server_message::Message::CharacterAdded(added)),
                    });
                }
                match chain.join() {
                    Ok((_, k)) => k,
                    Err(_) => continue,
                }
            } else {
                match chain.latest() {
                    Some((t, f)) if t == tick => f,
                    _ => continue,
                }
            };
            bytes += payload.len() + 8;
            frame.characters.push(pb::CharacterFrame {
                character_id: u64::from(id),
                payload,
            });
        }
        st.fresh.clear();
        let released = deferred
            .into_iter()
            .filter_map(|id| st.members.remove(&id).map(|key| (id, key)))
            .collect();
        out.push(pb::ServerMessage {
            message: Some(pb::server_message::Message::Frame(frame)),
        });
        (out, released)
    }

    /// The `CharacterAdded` of a member joining on `chain`: its skeleton with the chain's
    /// codec layout, and the coded joints of a joint subset.
    fn character_added(
        &self,
        id: u32,
        key: &ChainKey,
        chain: &rigstream_codec::Chain,
    ) -> Option<pb::CharacterAdded> {
        let c = self.world.character(id)?;
        let entry = self.assets.entry(&c.asset)?;
        let mut skeleton = entry.imported.description.clone();
        chain.layout.write(&mut skeleton.codec_layout);
        let coded_joints = if key.joints.is_some() {
            chain.joint_map.iter().map(|&j| u32::from(j)).collect()
        } else {
            Vec::new()
        };
        Some(pb::CharacterAdded {
            character_id: u64::from(id),
            skeleton: Some(skeleton),
            coded_joints,
        })
    }
}

/// A simulation event as the wire names it.
fn wire_event(world: &World, e: &rigstream_sim::Event) -> pb::Event {
    let asset = world.character(e.character).map(|c| c.asset.clone());
    let clip = asset
        .as_ref()
        .filter(|_| e.clip != NO_CLIP)
        .and_then(|a| a.clips.get(e.clip as usize))
        .map(|c| c.name.clone())
        .unwrap_or_default();
    let marker = if e.kind == rigstream_sim::EventKind::MarkerReached {
        asset
            .as_ref()
            .and_then(|a| a.marker_names.get(e.marker as usize).cloned())
            .unwrap_or_default()
    } else {
        String::new()
    };
    pb::Event {
        tick: e.tick,
        sub_tick: e.sub_tick,
        character_id: u64::from(e.character),
        layer: u32::from(e.layer),
        kind: convert::event_kind(e.kind) as i32,
        clip,
        marker,
    }
}

fn now_unix_ns() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as i64)
}

/// What the codec encodes of a character this tick.
pub(super) fn pose_of(c: &rigstream_sim::Character) -> PoseRef<'_> {
    PoseRef {
        world: c.world,
        local: &c.pose,
        morph: &c.morph,
        physics: c.physics_weight,
    }
}
