//! A scene's lease in a shared store (PostgreSQL): taken before the scene's journal is read,
//! renewed by the scene thread, and carried by every write as its fencing epoch. A scene
//! whose lease was taken over stops at once ([`Held::keep`] answers `false`): the store
//! refuses its writes from then on anyway. A store of one process (SQLite) has no leases.

use std::sync::atomic::Ordering;
use std::sync::{Arc, OnceLock};
use std::time::{Duration, Instant};

use super::handle::SceneInfo;
use crate::error::Result;
use crate::store::{Lease, Store};

/// How long a lease runs without renewal: a stopped owner's scenes can be taken this long
/// after its last renewal.
pub const LEASE_TTL_MS: u64 = 3_000;

/// How often the scene thread renews (a third of the TTL: two renewals may fail in a row).
const RENEW_EVERY: Duration = Duration::from_millis(LEASE_TTL_MS / 3);

/// This process's name as a lease owner: host, process id and a random part, so a
/// restarted process is another owner.
pub fn owner_id() -> &'static str {
    static OWNER: OnceLock<String> = OnceLock::new();
    OWNER.get_or_init(|| {
        let host = std::fs::read_to_string("/proc/sys/kernel/hostname")
            .map(|h| h.trim().to_owned())
            .unwrap_or_else(|_| "host".into());
        let salt =
            crate::store::random_bytes(3).map_or_else(|_| "0".into(), |b| crate::store::hex(&b));
        format!("{host}/{}/{salt}", std::process::id())
    })
}

/// Takes `scene`'s lease when the store is shared: `Ok(None)` for a store without leases,
/// an error naming the holder when another owner's lease runs.
///
/// # Errors
/// [`crate::error::ServiceError::Unavailable`] when another process runs the scene; store
/// errors.
pub fn take(store: &Store, scene: &str) -> Result<Option<Held>> {
    if store.backend_name() != "postgres" {
        return Ok(None);
    }
    match store.acquire_lease(scene, owner_id(), LEASE_TTL_MS)? {
        Some(lease) => Ok(Some(Held {
            lease,
            renewed: Instant::now(),
            info: None,
        })),
        None => {
            let holder = store.lease(scene)?;
            Err(crate::error::ServiceError::Unavailable(match holder {
                Some(l) => format!(
                    "scene {scene} runs on {} (lease epoch {}, {} ms left); it is not \
                     started here",
                    l.owner, l.epoch, l.remaining_ms
                ),
                None => format!("scene {scene}'s lease could not be taken"),
            }))
        }
    }
}

/// Runs `f` (a scene's restore) while a thread renews `held` every renewal period, so a
/// restore longer than the TTL keeps its lease.
///
/// # Errors
/// `f`'s.
pub fn renewing<T: Send>(
    held: Option<&mut Held>,
    store: &Store,
    f: impl FnOnce() -> Result<T>,
) -> Result<T> {
    let Some(held) = held else {
        return f();
    };
    let done = std::sync::atomic::AtomicBool::new(false);
    std::thread::scope(|s| {
        let renewer = s.spawn(|| {
            while !done.load(Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(100));
                if !held.keep(store) {
                    return;
                }
            }
        });
        let r = f();
        done.store(true, Ordering::Relaxed);
        let _ = renewer.join();
        r
    })
}

/// Who else holds `scene`'s running lease in a shared store, if anyone.
///
/// # Errors
/// Store errors.
pub fn held_elsewhere(store: &Store, scene: &str) -> Result<Option<String>> {
    if store.backend_name() != "postgres" {
        return Ok(None);
    }
    Ok(store
        .lease(scene)?
        .filter(|l| l.remaining_ms > 0 && l.owner != owner_id())
        .map(|l| l.owner))
}

/// A lease this process holds.
#[derive(Debug)]
pub struct Held {
    lease: Lease,
    renewed: Instant,
    /// Where the scene says how long its lease holds ([`SceneInfo::may_answer`]).
    info: Option<Arc<SceneInfo>>,
}

impl Held {
    /// The fencing epoch every write of the scene carries.
    pub fn lease(&self) -> &Lease {
        &self.lease
    }

    /// Publishes the lease's validity on the scene's live numbers from now on.
    pub fn publish_to(&mut self, info: Arc<SceneInfo>) {
        // Counted from before the lease was taken: never later than the store's expiry.
        let until =
            super::handle::unix_ms() + LEASE_TTL_MS - self.renewed.elapsed().as_millis() as u64;
        info.lease_valid_until_ms.store(until, Ordering::Relaxed);
        self.info = Some(info);
    }

    /// Renews when due. `false` when the lease is lost: another owner took it, or the
    /// store could not renew it before it ran out.
    pub fn keep(&mut self, store: &Store) -> bool {
        if self.renewed.elapsed() < RENEW_EVERY {
            return true;
        }
        let asked = Instant::now();
        let asked_ms = super::handle::unix_ms();
        match store.renew_lease(&self.lease, LEASE_TTL_MS) {
            Ok(true) => {
                self.renewed = asked;
                if let Some(info) = &self.info {
                    info.lease_valid_until_ms
                        .store(asked_ms + LEASE_TTL_MS, Ordering::Relaxed);
                }
                true
            }
            Ok(false) => false,
            Err(e) => {
                tracing::warn!(scene = %self.lease.scene_id, "lease not renewed: {e}");
                self.renewed.elapsed() < Duration::from_millis(LEASE_TTL_MS)
            }
        }
    }
}
