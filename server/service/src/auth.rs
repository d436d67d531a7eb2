//! Bearer tokens (tenant + scope, stored hashed), short-lived WebSocket tickets, and the
//! per-token rate limit on control calls.

use std::collections::HashMap;
use std::num::NonZeroU32;
use std::sync::RwLock;
use std::time::{Duration, Instant};

use base64::Engine;
use governor::{DefaultKeyedRateLimiter, Quota, RateLimiter};

use crate::error::{Result, ServiceError};
use crate::store::{Store, TokenRow, random_bytes, sha256_hex};

/// What a token may do. Each level includes the ones below it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Scope {
    /// Read scenes, state and assets; subscribe.
    View = 1,
    /// Also change scenes: create, delete, spawn, command, upload.
    Control = 2,
    /// Also create tokens (and, in the operator tenant, tenants).
    Admin = 3,
}

impl Scope {
    /// From the stored level.
    pub fn from_level(l: u8) -> Option<Scope> {
        match l {
            1 => Some(Scope::View),
            2 => Some(Scope::Control),
            3 => Some(Scope::Admin),
            _ => None,
        }
    }

    /// The name used in messages.
    pub fn name(self) -> &'static str {
        match self {
            Scope::View => "view",
            Scope::Control => "control",
            Scope::Admin => "admin",
        }
    }
}

/// Who is calling.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Principal {
    /// The tenant.
    pub tenant_id: String,
    /// The token's id (rate limits are per token).
    pub token_id: String,
    /// The token's scope.
    pub scope: Scope,
}

impl Principal {
    /// Refuses unless the token has at least `need`.
    ///
    /// # Errors
    /// [`ServiceError::PermissionDenied`].
    pub fn require(&self, need: Scope) -> Result<()> {
        if self.scope >= need {
            Ok(())
        } else {
            Err(ServiceError::PermissionDenied(format!(
                "this call needs the `{}` scope; the token has `{}`",
                need.name(),
                self.scope.name()
            )))
        }
    }
}

struct Ticket {
    principal: Principal,
    scene_id: String,
    expires: Instant,
}

/// Tokens, tickets and rate limits.
pub struct Auth {
    tokens: RwLock<HashMap<String, TokenRow>>,
    tickets: std::sync::Mutex<HashMap<String, Ticket>>,
    ticket_ttl: Duration,
    control_limit: DefaultKeyedRateLimiter<String>,
    /// The most calls a token may make in one second, over a cluster.
    burst: u32,
    /// Token ids just looked up in the shared store and not found, with when: a client
    /// repeating a made-up token costs one lookup a second, not one a request.
    missed: std::sync::Mutex<HashMap<String, Instant>>,
    /// A store shared with other processes (PostgreSQL): tokens another process made are
    /// looked up there, and tickets live there, so each works on every edge.
    shared: Option<std::sync::Arc<Store>>,
}

impl std::fmt::Debug for Auth {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Auth").finish_non_exhaustive()
    }
}

fn b64(bytes: &[u8]) -> String {
    base64::engine::general_purpose::URL_SAFE_NO_PAD.encode(bytes)
}

/// The most unexpired tickets open at once (per tenant over a cluster, on a shared store).
const MAX_OPEN_TICKETS: u64 = 100_000;

/// The operator tenant (created on first start; its admins create tenants).
pub const OPERATOR_TENANT: &str = "default";

impl Auth {
    /// Loads every token from the store.
    ///
    /// # Errors
    /// Store errors.
    pub fn load(
        store: &std::sync::Arc<Store>,
        ticket_ttl_s: u32,
        control_per_s: u32,
    ) -> Result<Auth> {
        let tokens = store
            .tokens()?
            .into_iter()
            .map(|t| (t.id.clone(), t))
            .collect();
        let per_s = NonZeroU32::new(control_per_s).unwrap_or(NonZeroU32::MIN);
        let burst = NonZeroU32::new(control_per_s.saturating_mul(2)).unwrap_or(per_s);
        Ok(Auth {
            tokens: RwLock::new(tokens),
            tickets: std::sync::Mutex::new(HashMap::new()),
            ticket_ttl: Duration::from_secs(u64::from(ticket_ttl_s)),
            control_limit: RateLimiter::keyed(Quota::per_second(per_s).allow_burst(burst)),
            shared: (store.backend_name() == "postgres").then(|| store.clone()),
            burst: burst.get(),
            missed: std::sync::Mutex::new(HashMap::new()),
        })
    }

    /// Makes a token; returns its full secret form `rst_<id>.<secret>` (shown once).
    ///
    /// # Errors
    /// Store errors.
    pub fn create_token(
        &self,
        store: &Store,
        tenant: &str,
        scope: Scope,
    ) -> Result<(String, String)> {
        let id = crate::store::hex(&random_bytes(8)?);
        let secret = b64(&random_bytes(32)?);
        let row = TokenRow {
            id: id.clone(),
            tenant_id: tenant.to_owned(),
            secret_sha256: sha256_hex(secret.as_bytes()),
            scope: scope as u8,
        };
        store.insert_token(&row)?;
        self.tokens
            .write()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .insert(id.clone(), row);
        Ok((id.clone(), format!("rst_{id}.{secret}")))
    }

    /// Checks a bearer token.
    ///
    /// # Errors
    /// [`ServiceError::Unauthenticated`] naming what is wrong with it.
    pub fn verify(&self, token: &str) -> Result<Principal> {
        let bad = || {
            ServiceError::Unauthenticated(
                "the bearer token is not valid; tokens look like rst_<id>.<secret>".into(),
            )
        };
        let rest = token.strip_prefix("rst_").ok_or_else(bad)?;
        let (id, secret) = rest.split_once('.').ok_or_else(bad)?;
        let known = self
            .tokens
            .read()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .get(id)
            .cloned();
        let row = match known {
            Some(row) => row,
            None => self.shared_token(id).ok_or_else(bad)?,
        };
        // Both sides are hashes: comparing them leaks nothing about the secret.
        if sha256_hex(secret.as_bytes()) != row.secret_sha256 {
            return Err(bad());
        }
        Ok(Principal {
            tenant_id: row.tenant_id.clone(),
            token_id: row.id.clone(),
            scope: Scope::from_level(row.scope).ok_or_else(bad)?,
        })
    }

    /// A token another process of a cluster made, from the shared store (kept once found).
    fn shared_token(&self, id: &str) -> Option<TokenRow> {
        let store = self.shared.as_ref()?;
        // Ids are hex (`create_token`): anything else is not looked up.
        if id.is_empty() || id.len() > 32 || !id.bytes().all(|b| b.is_ascii_hexdigit()) {
            return None;
        }
        {
            let mut missed = self
                .missed
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner);
            if missed.len() > 4096 {
                missed.clear();
            }
            if missed
                .get(id)
                .is_some_and(|t| t.elapsed() < Duration::from_secs(1))
            {
                return None;
            }
        }
        let Some(row) = store.token(id).ok().flatten() else {
            self.missed
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner)
                .insert(id.to_owned(), Instant::now());
            return None;
        };
        self.tokens
            .write()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .insert(row.id.clone(), row.clone());
        Some(row)
    }

    /// Checks an `Authorization` header value.
    ///
    /// # Errors
    /// [`ServiceError::Unauthenticated`].
    pub fn verify_header(&self, header: Option<&str>) -> Result<Principal> {
        let h = header.ok_or_else(|| {
            ServiceError::Unauthenticated(
                "no credentials: send `Authorization: Bearer <token>`".into(),
            )
        })?;
        let token = h
            .strip_prefix("Bearer ")
            .or_else(|| h.strip_prefix("bearer "))
            .ok_or_else(|| {
                ServiceError::Unauthenticated(
                    "the Authorization header must be `Bearer <token>`".into(),
                )
            })?;
        self.verify(token.trim())
    }

    /// Counts a control call against the token's rate.
    ///
    /// # Errors
    /// [`ServiceError::RateLimited`].
    pub fn check_rate(&self, p: &Principal) -> Result<()> {
        let refused = || {
            ServiceError::RateLimited(
                "too many control calls for this token; slow down and retry".into(),
            )
        };
        self.control_limit
            .check_key(&p.token_id)
            .map_err(|_| refused())?;
        // Over every process of a shared store too: the burst in any one second.
        if let Some(store) = &self.shared {
            let window = (crate::scene::unix_ms() / 1000) as i64;
            match store.count_call(&p.token_id, window, u64::from(self.burst)) {
                Ok(true) => {}
                Ok(false) => return Err(refused()),
                // The limit protects the service; a store that does not answer fails
                // the call's own work anyway.
                Err(e) => tracing::warn!("cluster rate count: {e}"),
            }
        }
        Ok(())
    }

    /// Issues a single-use ticket for a browser's WebSocket to `scene_id`.
    ///
    /// # Errors
    /// Randomness failure.
    pub fn create_ticket(&self, p: &Principal, scene_id: &str) -> Result<(String, Instant)> {
        let ticket = format!("rtk_{}", b64(&random_bytes(24)?));
        let expires = Instant::now() + self.ticket_ttl;
        if let Some(store) = &self.shared {
            let now = crate::scene::unix_ms() as i64;
            let row = rigstream_store::TicketRow {
                sha256: sha256_hex(ticket.as_bytes()),
                tenant_id: p.tenant_id.clone(),
                token_id: p.token_id.clone(),
                scope: p.scope as u8,
                scene_id: scene_id.to_owned(),
                expires_ms: now + self.ticket_ttl.as_millis() as i64,
            };
            if !store.put_ticket(&row, now, MAX_OPEN_TICKETS)? {
                return Err(ServiceError::RateLimited(
                    "too many open tickets; use the ones issued".into(),
                ));
            }
            return Ok((ticket, expires));
        }
        let mut t = self
            .tickets
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        let now = Instant::now();
        t.retain(|_, v| v.expires > now);
        if t.len() as u64 >= MAX_OPEN_TICKETS {
            return Err(ServiceError::RateLimited(
                "too many open tickets; use the ones issued".into(),
            ));
        }
        t.insert(
            ticket.clone(),
            Ticket {
                principal: p.clone(),
                scene_id: scene_id.to_owned(),
                expires,
            },
        );
        Ok((ticket, expires))
    }

    /// Redeems a ticket for `scene_id` (once).
    ///
    /// # Errors
    /// [`ServiceError::Unauthenticated`] for an unknown, used or expired ticket, or one for
    /// another scene.
    pub fn redeem_ticket(&self, ticket: &str, scene_id: &str) -> Result<Principal> {
        if let Some(store) = &self.shared {
            return self.redeem_shared(store, ticket, scene_id);
        }
        let mut t = self
            .tickets
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        let entry = t.remove(ticket).ok_or_else(|| {
            ServiceError::Unauthenticated(
                "unknown or already used ticket; ask POST /v1/scenes/{id}/tickets for a new one"
                    .into(),
            )
        })?;
        if entry.expires <= Instant::now() {
            return Err(ServiceError::Unauthenticated(
                "the ticket has expired; ask for a new one".into(),
            ));
        }
        if entry.scene_id != scene_id {
            return Err(ServiceError::Unauthenticated(format!(
                "the ticket is for scene {}, not {scene_id}",
                entry.scene_id
            )));
        }
        Ok(entry.principal)
    }

    /// [`Auth::redeem_ticket`] on a shared store: taken from it, so it works once, on
    /// whichever edge the client connects to.
    fn redeem_shared(&self, store: &Store, ticket: &str, scene_id: &str) -> Result<Principal> {
        let row = store
            .take_ticket(&sha256_hex(ticket.as_bytes()))?
            .ok_or_else(|| {
                ServiceError::Unauthenticated(
                "unknown or already used ticket; ask POST /v1/scenes/{id}/tickets for a new one"
                    .into(),
            )
            })?;
        if row.expires_ms <= crate::scene::unix_ms() as i64 {
            return Err(ServiceError::Unauthenticated(
                "the ticket has expired; ask for a new one".into(),
            ));
        }
        if row.scene_id != scene_id {
            return Err(ServiceError::Unauthenticated(format!(
                "the ticket is for scene {}, not {scene_id}",
                row.scene_id
            )));
        }
        let scope = Scope::from_level(row.scope).ok_or_else(|| {
            ServiceError::Unauthenticated("the ticket's scope is not known".into())
        })?;
        Ok(Principal {
            tenant_id: row.tenant_id,
            token_id: row.token_id,
            scope,
        })
    }
}
