//! Live takes' admission: one push stream's state ([`LivePush`]: its scene and character,
//! a token bucket on its sample rate, what it has recorded), the tenants' journal-bytes
//! quota ([`LiveQuota`]), and [`App::live_push`], which sends an admitted message to its
//! scene as a journaled [`Op::Live`]. The scene checks the samples against the character
//! (`scene/live.rs`).

use std::collections::{HashMap, VecDeque};
use std::sync::Mutex;
use std::time::Instant;

use prost::Message;
use rigstream_proto::v1 as pb;
use tokio::sync::oneshot;

use crate::app::App;
use crate::auth::{Principal, Scope};
use crate::error::{Result, ServiceError};
use crate::scene::Op;
use crate::store::Store;

/// Each tenant's journal bytes held by live takes, read from the store on first use and
/// kept up to date as pushes are accepted; and each live character's sample bucket, shared
/// by every stream into it (two streams into one character share its rate).
#[derive(Debug, Default)]
pub struct LiveQuota {
    used: Mutex<HashMap<String, u64>>,
    buckets: Mutex<HashMap<(String, u64), (f64, Instant)>>,
}

impl LiveQuota {
    /// Counts `bytes` more for `tenant`, or refuses them past `limit`.
    fn reserve(&self, store: &Store, tenant: &str, bytes: u64, limit: u64) -> Result<()> {
        let lock = || {
            self.used
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner)
        };
        // The store is read without the lock held (other tenants' pushes go on meanwhile).
        let cached = lock().get(tenant).copied();
        let stored = match cached {
            Some(_) => 0,
            None => store.tenant_live_bytes(tenant)?,
        };
        let mut used = lock();
        let have = *used.entry(tenant.to_owned()).or_insert(stored);
        if have + bytes > limit {
            return Err(ServiceError::QuotaExceeded(format!(
                "the tenant's live takes hold {have} journal bytes and this push adds {bytes}: \
                 past limits.live_journal_bytes_per_tenant ({limit}); delete scenes whose \
                 takes are no longer needed"
            )));
        }
        used.insert(tenant.to_owned(), have + bytes);
        Ok(())
    }

    /// Gives back `bytes` a refused push had reserved.
    fn release(&self, tenant: &str, bytes: u64) {
        let mut used = self
            .used
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        if let Some(n) = used.get_mut(tenant) {
            *n = n.saturating_sub(bytes);
        }
    }

    /// Drops `tenant`'s count, so the next push reads it from the store, and the buckets
    /// of `scene`'s characters (after the scene, and its takes, were deleted).
    pub fn forget(&self, tenant: &str, scene: &str) {
        self.used
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .remove(tenant);
        self.buckets
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .retain(|(s, _), _| s != scene);
    }

    /// Takes `cost` samples from the character's bucket (`rate` a second, holding a quarter
    /// second's worth and at least 16), or refuses them.
    fn take(&self, scene: &str, character: u64, cost: f64, rate: f64) -> Result<()> {
        let capacity = (rate / 4.0).max(16.0);
        let now = Instant::now();
        let mut buckets = self
            .buckets
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        if buckets.len() >= 4096 {
            // Buckets idle long enough to have refilled are full: dropping them loses nothing.
            let full_after = capacity / rate;
            buckets.retain(|_, (_, at)| now.duration_since(*at).as_secs_f64() < full_after);
        }
        let (tokens, at) = buckets
            .entry((scene.to_owned(), character))
            .or_insert((capacity, now));
        *tokens = (*tokens + now.duration_since(*at).as_secs_f64() * rate).min(capacity);
        *at = now;
        if *tokens < cost {
            return Err(ServiceError::RateLimited(format!(
                "samples pushed into character {character} faster than \
                 limits.live_samples_per_s ({rate} a second, over every stream into it); the \
                 samples before this message are recorded"
            )));
        }
        *tokens -= cost;
        Ok(())
    }
}

/// One push stream on the server.
#[derive(Debug, Default)]
pub struct LivePush {
    scene_id: String,
    character_id: u64,
    reply: pb::PushPosesResponse,
    /// The accepted messages' journal commits not yet seen, oldest first.
    commits: VecDeque<oneshot::Receiver<rigstream_store::Result<()>>>,
}

impl LivePush {
    /// What the stream has recorded so far.
    pub fn reply(&self) -> pb::PushPosesResponse {
        self.reply
    }

    /// The stream's next message with its scene and character filled in, once it carries
    /// something and names no other character.
    fn admit(&mut self, mut m: pb::PushPosesRequest) -> Result<pb::PushPosesRequest> {
        if m.scene_id.len() > 128 {
            return Err(ServiceError::InvalidArgument(
                "scene_id is at most 128 bytes".into(),
            ));
        }
        if self.scene_id.is_empty() {
            if m.scene_id.is_empty() {
                return Err(ServiceError::InvalidArgument(
                    "a push stream's first message names scene_id and character_id".into(),
                ));
            }
            self.scene_id.clone_from(&m.scene_id);
            self.character_id = m.character_id;
        } else if (!m.scene_id.is_empty() && m.scene_id != self.scene_id)
            || (m.character_id != 0 && m.character_id != self.character_id)
        {
            return Err(ServiceError::InvalidArgument(format!(
                "a push stream feeds one character (scene {}, character {}); open another \
                 stream for another",
                self.scene_id, self.character_id
            )));
        }
        if m.start.is_none() && m.samples.is_empty() && !m.end {
            return Err(ServiceError::InvalidArgument(
                "a push message carries `start`, samples or `end`".into(),
            ));
        }
        m.scene_id.clone_from(&self.scene_id);
        m.character_id = self.character_id;
        Ok(m)
    }
}

impl App {
    /// One message of a push stream: admitted ([`LivePush`]), counted against the
    /// tenant's live journal bytes, then applied and journaled by its scene (the commit is
    /// awaited by [`App::live_finish`], so a slow disk does not hold the next sample).
    ///
    /// # Errors
    /// Scope, not found, what the stream's limits, the quota or the scene refuse.
    pub async fn live_push(
        &self,
        p: &Principal,
        push: &mut LivePush,
        m: pb::PushPosesRequest,
    ) -> Result<()> {
        // Every commit that has landed is looked at, oldest first: a failed one ends the
        // stream even when a later one succeeded.
        while let Some(c) = push.commits.front_mut() {
            match c.try_recv() {
                Ok(r) => {
                    push.commits.pop_front();
                    r?;
                }
                Err(oneshot::error::TryRecvError::Empty) => break,
                Err(oneshot::error::TryRecvError::Closed) => {
                    return Err(ServiceError::Internal("the journal writer stopped".into()));
                }
            }
        }
        let req = push.admit(m)?;
        // Who pushes, into a scene of theirs, before anything is counted for the character.
        self.gate(p, Scope::Control)?;
        self.scene(p, &req.scene_id)?;
        let rate = f64::from(self.config.limits.live_samples_per_s);
        let cost = req.samples.len().max(1) as f64;
        self.live_quota
            .take(&req.scene_id, req.character_id, cost, rate)?;
        let samples = req.samples.len() as u64;
        let last = req.samples.last().map(|s| s.sequence);
        let bytes = req.encoded_len() as u64;
        let limit = self.config.limits.live_journal_bytes_per_tenant;
        self.live_quota
            .reserve(&self.store, &p.tenant_id, bytes, limit)?;
        let scene_id = req.scene_id.clone();
        let accepted = match self.submit(p, &scene_id, Op::Live(req)).await {
            Ok(a) => a,
            Err(e) => {
                self.live_quota.release(&p.tenant_id, bytes);
                return Err(e);
            }
        };
        let ack = pb::Ack::decode(accepted.response.as_slice())
            .map_err(|e| ServiceError::Internal(format!("live push response: {e}")))?;
        push.reply.samples += samples;
        if let Some(s) = last {
            push.reply.last_sequence = s;
        }
        push.reply.last_tick = ack.tick;
        push.reply.journal_seq = ack.journal_seq;
        push.commits.extend(accepted.commit);
        Ok(())
    }

    /// The end of a push stream: every message committed, and what it recorded.
    ///
    /// # Errors
    /// The journal's commit error.
    pub async fn live_finish(&self, push: &mut LivePush) -> Result<pb::PushPosesResponse> {
        while let Some(c) = push.commits.pop_front() {
            c.await
                .map_err(|_| ServiceError::Internal("the journal writer stopped".into()))??;
        }
        Ok(push.reply)
    }
}
