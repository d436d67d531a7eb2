//! Each tick's publication: events buffered for the subscribers that want them, viewers'
//! tiers refreshed (`viewers.rs`), membership, one encode per due chain (equal layouts
//! batched on vector lanes), the fan-out of each subscriber's frame through its bounded
//! queue, and what each viewer was sent recorded against its budget.

use std::collections::{BTreeSet, HashMap};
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
use super::subscriber::{Filter, Sub, SubState};
use crate::convert;

/// Events a subscriber keeps for its next frame, at most.
const MAX_BUFFERED_EVENTS: usize = 10_000;

impl Actor {
    /// Publishes tick `tick` to every subscriber.
    pub(super) fn publish(&mut self, tick: u64) {
        self.drop_closed_subscribers();
        if !self.subs.is_empty() {
            self.buffer_events();
            // Viewers' tiers: what each viewer's members should be from this tick.
            self.views.refresh(
                &mut self.subs,
                &self.sim.runner.scenario.world,
                self.sim.epoch,
                &mut self.sim.assets,
                &self.metrics,
            );
            // Membership first: chains are made before this tick's encode.
            for si in 0..self.subs.len() {
                if tick.is_multiple_of(u64::from(self.subs[si].options.rate)) {
                    self.update_members(si);
                }
            }
            self.ensure_watched_poses();
            self.encode_due_chains(tick);
            self.fan_out(tick, false);
            // What each viewer was sent, against its budget.
            self.views.record(
                &mut self.subs,
                &self.chains,
                &self.sim.assets,
                tick,
                &self.metrics,
            );
        }
        self.update_demand();
        let world = &self.sim.runner.scenario.world;
        self.metrics
            .evaluated_characters
            .inc_by(world.evaluated_characters() as u64);
    }

    /// Characters that joined a subscription since the world's pose demand was set were
    /// skipped by this tick's Evaluate stage: their poses are evaluated now.
    fn ensure_watched_poses(&mut self) {
        if Some(self.chains.version()) == self.demand_version {
            return;
        }
        let (ids, _) = self.chains.watched();
        self.sim.runner.scenario.world.ensure_poses(&ids);
    }

    /// The next ticks evaluate the watched characters (and those a rule of the world reads):
    /// `rigstream_sim::demand`.
    fn update_demand(&mut self) {
        if Some(self.chains.version()) == self.demand_version {
            return;
        }
        let (ids, version) = self.chains.watched();
        let world = &mut self.sim.runner.scenario.world;
        world.set_pose_demand(rigstream_sim::PoseDemand::only(ids));
        self.demand_version = Some(version);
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
        self.metrics.chains_encoded.inc_by(due.len() as u64);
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
        self.ensure_watched_poses();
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
    ///
    /// Stages: [`Actor::plan_deliveries`] (backpressure, resyncs, and a frame of its own for
    /// every subscriber whose members changed), [`share_groups`] (steady subscribers with
    /// equal members and events share one frame), [`FrameBuilder::build_steady`] once per
    /// group in parallel, then [`Actor::deliver`].
    pub(super) fn fan_out(&mut self, now: u64, catch_up: bool) {
        let world = &self.sim.runner.scenario.world;
        let frames = FrameBuilder {
            scene_id: &self.id,
            hz: world.tick_hz(),
            world,
            assets: &self.sim.assets,
            max_frame_bytes: self.limits.max_frame_bytes,
            time_ns: now_unix_ns(),
            live: super::live::live_marks(world),
        };
        let mut plan = plan_deliveries(
            &mut self.subs,
            &mut self.chains,
            &frames,
            &self.metrics,
            self.limits.max_behind_s,
            now,
            catch_up,
        );
        let (group_of, leaders) = share_groups(&self.subs, &plan.steady);
        let chains = &self.chains;
        let subs = &self.subs;
        let built: Vec<prost::bytes::Bytes> = leaders
            .par_iter()
            .map(|&leader| frames.build_steady(&subs[leader].state, chains, now))
            .collect();
        self.metrics
            .frames_built
            .inc_by((plan.own.len() + built.len()) as u64);
        for (&si, &g) in plan.steady.iter().zip(&group_of) {
            plan.own.push((si, vec![built[g].clone()]));
        }
        self.deliver(plan);
    }

    /// Queues each planned batch (a subscriber whose queue filled meanwhile misses it),
    /// then releases the members that did not fit and closes the subscribers that fell
    /// behind.
    fn deliver(&mut self, plan: Plan) {
        for (si, batch) in plan.own {
            let s = &mut self.subs[si];
            // Steady frames carried the buffered events.
            s.state.event_buf.clear();
            let bytes: usize = batch.iter().map(prost::bytes::Bytes::len).sum();
            if s.tx.try_send(batch).is_ok() {
                self.metrics.frames_sent.inc();
                s.state.sent.bytes = s.state.sent.bytes.saturating_add(bytes as u32);
            } else {
                s.state.sent = super::viewers::Sent::default();
            }
        }
        for (id, key) in plan.to_release {
            self.chains.release(id, &key);
        }
        for si in plan.closed.into_iter().rev() {
            let s = self.subs.swap_remove(si);
            self.metrics.count_close("fell_behind");
            membership::release_all(s, &mut self.chains);
        }
    }
}

/// What [`plan_deliveries`] decided for one tick's fan-out.
struct Plan {
    /// Subscribers with their batch built (in subscriber order, then the steady ones).
    own: Vec<(usize, Batch)>,
    /// Due subscribers in steady state, whose frame is shared ([`SubState::is_steady`]).
    steady: Vec<usize>,
    /// Members that did not fit their frame, to release.
    to_release: Vec<(u32, ChainKey)>,
    /// Subscribers that stayed behind too long, ascending.
    closed: Vec<usize>,
}

/// Decides each subscriber's part of tick `now`: nothing (not due, or its queue is full,
/// counted by [`fell_behind`]), its own batch built now (members changed, skipped ticks, a
/// resync), or a place among the steady subscribers.
fn plan_deliveries(
    subs: &mut [Sub],
    chains: &mut ChainTable,
    frames: &FrameBuilder<'_>,
    metrics: &crate::metrics::Metrics,
    max_behind_s: f32,
    now: u64,
    catch_up: bool,
) -> Plan {
    let max_behind = (f64::from(max_behind_s) * f64::from(frames.hz)) as u64;
    let mut plan = Plan {
        own: Vec::new(),
        steady: Vec::new(),
        to_release: Vec::new(),
        closed: Vec::new(),
    };
    for (si, s) in subs.iter_mut().enumerate() {
        let rate = u64::from(s.options.rate);
        if (!catch_up && !now.is_multiple_of(rate)) || (catch_up && s.state.behind_since.is_none())
        {
            continue;
        }
        if s.tx.capacity() == 0 {
            if !catch_up {
                metrics.frames_dropped.inc();
                if fell_behind(s, now, max_behind, max_behind_s) {
                    plan.closed.push(si);
                }
            }
            continue;
        }
        let resync = s.state.behind_since.take().is_some()
            || s.control.resync.swap(false, Ordering::Relaxed);
        if resync {
            metrics.resyncs.inc();
        }
        if !catch_up && s.state.is_steady(resync) {
            plan.steady.push(si);
            continue;
        }
        // A catch-up sends each member's keyframe at its chain's latest tick: the paused
        // tick for chains first encoded while paused, an earlier tick of the rate's grid for
        // chains other subscribers share. One frame per such tick, oldest first.
        let ticks = if catch_up {
            chain_ticks(&s.state, chains)
        } else {
            vec![now]
        };
        let mut batch = Vec::new();
        for tick in ticks {
            let (messages, deferred) = frames.build(s, chains, tick, resync);
            plan.to_release.extend(deferred);
            batch.extend(messages.iter().map(encode));
        }
        plan.own.push((si, batch));
    }
    plan
}

/// The distinct latest ticks of the chains `st`'s members stream on, ascending (none when
/// no member's chain has encoded yet).
fn chain_ticks(st: &SubState, chains: &ChainTable) -> Vec<u64> {
    let ticks: std::collections::BTreeSet<u64> = st
        .members
        .iter()
        .filter_map(|(&id, key)| Some(chains.get(id)?.get(key)?.latest()?.0))
        .collect();
    ticks.into_iter().collect()
}

/// Groups the steady subscribers `steady` by equal members and buffered events: each one's
/// group, and each group's first subscriber (whose state its frame is built from).
/// Candidates are found by [`SubState::members_hash`], then compared.
fn share_groups(subs: &[Sub], steady: &[usize]) -> (Vec<usize>, Vec<usize>) {
    let mut by_hash: HashMap<u64, Vec<usize>> = HashMap::new();
    let mut leaders: Vec<usize> = Vec::new();
    let group_of = steady
        .iter()
        .map(|&si| {
            let st = &subs[si].state;
            let candidates = by_hash.entry(st.members_hash).or_default();
            let same = |&&g: &&usize| {
                let lead = &subs[leaders[g]].state;
                lead.members == st.members && lead.event_buf == st.event_buf
            };
            if let Some(&g) = candidates.iter().find(same) {
                return g;
            }
            leaders.push(si);
            candidates.push(leaders.len() - 1);
            leaders.len() - 1
        })
        .collect();
    (group_of, leaders)
}

/// A server message as the transports send it.
fn encode(m: &pb::ServerMessage) -> prost::bytes::Bytes {
    m.encode_to_vec().into()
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
    /// The server time every frame of this fan-out carries.
    time_ns: i64,
    /// The scene's live takes and the sample each shows.
    live: Vec<pb::LiveMark>,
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
    ) -> (Vec<pb::ServerMessage>, Vec<(u32, ChainKey)>) {
        let st = &mut s.state;
        let mut out = Vec::new();
        let mut frame = self.frame(tick, st.members.len());
        frame.events = std::mem::take(&mut st.event_buf);
        frame.removed_characters = std::mem::take(&mut st.removed);
        frame.skipped_ticks = std::mem::take(&mut st.skipped);
        let mut bytes = 0usize;
        let mut deferred = Vec::new();
        let mut sent_fresh = Vec::new();
        for (&id, key) in &st.members {
            let Some(chain) = chains.get_mut(id).and_then(|c| c.get_mut(key)) else {
                continue;
            };
            // A keyframe continues from its chain's latest tick: a chain at another tick
            // (not encoded this tick, or a catch-up's other tick) waits for its own frame.
            if chain.latest().is_none_or(|(t, _)| t != tick) {
                continue;
            }
            let fresh = st.fresh.contains(&id);
            let payload = if fresh || resync {
                if fresh {
                    if bytes > self.max_frame_bytes {
                        deferred.push(id);
                        continue;
                    }
                    let Some((added, skeleton_len)) =
                        self.character_added(id, key, chain, &mut st.skeletons)
                    else {
                        continue;
                    };
                    bytes += added.skeleton.as_ref().map_or(0, Message::encoded_len);
                    let m = pb::ServerMessage {
                        message: Some(pb::server_message::Message::CharacterAdded(added)),
                    };
                    let len = m.encoded_len() as u32;
                    st.sent.one_off = st.sent.one_off.saturating_add(len);
                    // The message without the skeleton it carried the first time.
                    st.sent.added.push((id, len.saturating_sub(skeleton_len)));
                    out.push(m);
                    sent_fresh.push(id);
                }
                match chain.join() {
                    Ok((_, k)) => {
                        st.sent.one_off = st.sent.one_off.saturating_add(k.len() as u32);
                        st.sent.keyframes.push((id, k.len() as u32));
                        k
                    }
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
        for id in &sent_fresh {
            st.fresh.remove(id);
        }
        let released = deferred
            .into_iter()
            .filter_map(|id| st.remove_member(id).map(|key| (id, key)))
            .collect();
        out.push(pb::ServerMessage {
            message: Some(pb::server_message::Message::Frame(
                super::live::with_live_marks(&self.live, frame),
            )),
        });
        (out, released)
    }

    /// An empty frame of `tick` with room for `members` characters.
    fn frame(&self, tick: u64, members: usize) -> pb::Frame {
        pb::Frame {
            scene_id: self.scene_id.to_owned(),
            tick,
            sim_time_s: tick as f64 / f64::from(self.hz),
            server_time_unix_ns: self.time_ns,
            characters: Vec::with_capacity(members),
            events: Vec::new(),
            removed_characters: Vec::new(),
            skipped_ticks: 0,
            live: Vec::new(),
        }
    }

    /// The frame of a steady subscriber ([`SubState::is_steady`]) with state `st`: every
    /// member's delta of `tick` and the buffered events, encoded. It reads `st` and the
    /// chains only, so subscribers with equal members and events get it from one build.
    fn build_steady(&self, st: &SubState, chains: &ChainTable, tick: u64) -> prost::bytes::Bytes {
        let mut frame = self.frame(tick, st.members.len());
        frame.events.clone_from(&st.event_buf);
        for (&id, key) in &st.members {
            let latest = chains.get(id).and_then(|c| c.get(key)?.latest());
            if let Some((t, payload)) = latest
                && t == tick
            {
                frame.characters.push(pb::CharacterFrame {
                    character_id: u64::from(id),
                    payload,
                });
            }
        }
        encode(&pb::ServerMessage {
            message: Some(pb::server_message::Message::Frame(
                super::live::with_live_marks(&self.live, frame),
            )),
        })
    }

    /// The `CharacterAdded` of a member joining on `chain`: its skeleton with the chain's
    /// codec layout, and the coded joints of a joint subset; and the bytes of the skeleton
    /// description in it. The skeleton goes in full the first time this subscriber gets it
    /// (its id is then added to `sent`), as `asset_hash` and `skeleton_id` only after that.
    fn character_added(
        &self,
        id: u32,
        key: &ChainKey,
        chain: &rigstream_codec::Chain,
        sent: &mut BTreeSet<u32>,
    ) -> Option<(pb::CharacterAdded, u32)> {
        let c = self.world.character(id)?;
        let entry = self.assets.entry(&c.asset)?;
        let skeleton_id = self.assets.skeleton_id(&c.asset)?;
        let (mut skeleton, skeleton_len) = if sent.insert(skeleton_id) {
            let full = entry.imported.description.clone();
            let len = Message::encoded_len(&full) as u32;
            (full, len)
        } else {
            let stub = pb::SkeletonDescription {
                asset_hash: entry.imported.description.asset_hash.clone(),
                ..Default::default()
            };
            (stub, 0)
        };
        skeleton.skeleton_id = skeleton_id;
        chain.layout.write(&mut skeleton.codec_layout);
        let coded_joints = if key.joints.is_some() {
            chain.joint_map.iter().map(|&j| u32::from(j)).collect()
        } else {
            Vec::new()
        };
        let added = pb::CharacterAdded {
            character_id: u64::from(id),
            skeleton: Some(skeleton),
            coded_joints,
        };
        Some((added, skeleton_len))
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
