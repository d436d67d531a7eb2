//! Shared review of a take: a room per tenant and take (asset hash) that reviewers join over
//! a WebSocket (`/v1/reviews/{hash}/ws`). One member drives the playhead (time, speed,
//! playing, loop range) and the server relays each move to the others; driving needs a
//! control token and passes only explicitly: the driver hands over to a member or lets go,
//! and a request while someone drives is passed to the driver. Marker changes reach every
//! member. The room lives in memory (a playhead is live state); markers are stored.
//!
//! Messages are JSON text. Client to server: `{"drive": true|false}`,
//! `{"handOver": MEMBER}`, `{"playhead": {"tS", "speed", "playing", "loop": [A, B] | null,
//! "sentUnixMs"?}}` (the driver's send time, relayed as it is).
//! Server to client: `{"joined": {"you", "driver", "playhead", "markers"}}`,
//! `{"driver": MEMBER | null}`, `{"playhead": {…, "by", "serverUnixMs"}}`,
//! `{"driveRequested": MEMBER}`, `{"marker": MARKER}` (added), `{"markerDeleted": ID}`,
//! `{"refused": REASON}`. A member that does not keep up with its queue is dropped from
//! the room (its socket closes; joining again brings the whole state).

use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use axum::extract::ws::{Message, WebSocket};
use serde_json::{Value, json};
use tokio::sync::mpsc;

use crate::app::App;
use crate::auth::{Principal, Scope};

/// The most members a room holds.
pub const MAX_MEMBERS: usize = 32;
/// The most members a tenant holds across its rooms (which bounds its rooms too).
pub const MAX_MEMBERS_PER_TENANT: usize = 128;
/// The most playhead moves a driver may send a second (more are refused, not queued).
pub const MAX_MOVES_PER_S: u32 = 120;
/// Messages queued for a member that reads slowly; past it, moves to it are dropped (the
/// next one carries the whole playhead).
const QUEUE: usize = 64;

struct Member {
    scope: Scope,
    tx: mpsc::Sender<String>,
}

#[derive(Default)]
struct Room {
    members: HashMap<u64, Member>,
    driver: Option<u64>,
    playhead: Option<Value>,
}

impl Room {
    /// Queues `text` for every member but `except`; a member whose queue is full is dropped
    /// (its sender goes, so its socket's loop ends), so no one holds a stale view.
    fn send_all(&mut self, text: &str, except: Option<u64>) {
        self.members
            .retain(|id, m| Some(*id) == except || m.tx.try_send(text.to_owned()).is_ok());
        if self.driver.is_some_and(|d| !self.members.contains_key(&d)) {
            self.driver = None;
            let free = json!({"driver": Value::Null}).to_string();
            self.members
                .retain(|_, m| m.tx.try_send(free.clone()).is_ok());
        }
    }
}

/// Every open review room.
#[derive(Default)]
pub struct Reviews {
    rooms: Mutex<HashMap<(String, String), Room>>,
    next: AtomicU64,
}

impl std::fmt::Debug for Reviews {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Reviews").finish_non_exhaustive()
    }
}

fn now_ms() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as u64)
}

/// A playhead as a client sent it, checked: the fields named, finite and in range.
fn checked_playhead(v: &Value) -> Result<Value, String> {
    let num = |k: &str, lo: f64, hi: f64| -> Result<f64, String> {
        let x = v
            .get(k)
            .and_then(Value::as_f64)
            .ok_or(format!("playhead.{k}: a number is needed"))?;
        if x.is_finite() && (lo..=hi).contains(&x) {
            Ok(x)
        } else {
            Err(format!("playhead.{k} = {x}: it must be {lo}..={hi}"))
        }
    };
    let t = num("tS", 0.0, 86_400.0)?;
    let speed = num("speed", -16.0, 16.0)?;
    let playing = v
        .get("playing")
        .and_then(Value::as_bool)
        .ok_or("playhead.playing: true or false is needed")?;
    let lp = match v.get("loop") {
        None | Some(Value::Null) => Value::Null,
        Some(Value::Array(a)) if a.len() == 2 => {
            let (x, y) = (
                a[0].as_f64().unwrap_or(f64::NAN),
                a[1].as_f64().unwrap_or(f64::NAN),
            );
            if !(x.is_finite() && y.is_finite() && 0.0 <= x && x < y && y <= 86_400.0) {
                return Err("playhead.loop: [start, end] with 0 <= start < end <= 86400".into());
            }
            json!([x, y])
        }
        Some(_) => return Err("playhead.loop: [start, end] or null".into()),
    };
    let mut out = json!({"tS": t, "speed": speed, "playing": playing, "loop": lp});
    // The driver's own send time, passed through as it is (a finite number), so followers
    // can time the whole path.
    if let Some(sent) = v
        .get("sentUnixMs")
        .and_then(Value::as_f64)
        .filter(|x| x.is_finite())
    {
        out["sentUnixMs"] = json!(sent);
    }
    Ok(out)
}

impl Reviews {
    /// Tells the take's room (if open) of a marker change: `{"marker": …}` or
    /// `{"markerDeleted": id}` (changes, not the list, so messages stay small and in any
    /// order give the same set).
    pub fn announce(&self, tenant: &str, hash: &str, change: &Value) {
        let mut rooms = self.lock();
        if let Some(room) = rooms.get_mut(&(tenant.to_owned(), hash.to_owned())) {
            room.send_all(&change.to_string(), None);
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, HashMap<(String, String), Room>> {
        self.rooms
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    fn join(
        &self,
        key: &(String, String),
        scope: Scope,
    ) -> Result<(u64, mpsc::Receiver<String>, Value), String> {
        let mut rooms = self.lock();
        let tenant_members: usize = rooms
            .iter()
            .filter(|(k, _)| k.0 == key.0)
            .map(|(_, r)| r.members.len())
            .sum();
        if tenant_members >= MAX_MEMBERS_PER_TENANT {
            return Err(format!(
                "the tenant has {MAX_MEMBERS_PER_TENANT} reviewers in its rooms"
            ));
        }
        let room = rooms.entry(key.clone()).or_default();
        if room.members.len() >= MAX_MEMBERS {
            return Err(format!("the review has {MAX_MEMBERS} members"));
        }
        let id = self.next.fetch_add(1, Ordering::Relaxed) + 1;
        let (tx, rx) = mpsc::channel(QUEUE);
        room.members.insert(id, Member { scope, tx });
        Ok((
            id,
            rx,
            json!({"you": id, "driver": room.driver, "playhead": room.playhead}),
        ))
    }

    fn leave(&self, key: &(String, String), id: u64) {
        let mut rooms = self.lock();
        let Some(room) = rooms.get_mut(key) else {
            return;
        };
        room.members.remove(&id);
        if room.driver == Some(id) {
            room.driver = None;
            room.send_all(&json!({"driver": Value::Null}).to_string(), None);
        }
        if room.members.is_empty() {
            rooms.remove(key);
        }
    }

    /// One message from member `id`: the reply to it alone, if any.
    fn handle(&self, key: &(String, String), id: u64, text: &str) -> Option<String> {
        let refuse = |r: &str| Some(json!({"refused": r}).to_string());
        let Ok(v) = serde_json::from_str::<Value>(text) else {
            return refuse("a JSON object is needed: drive, handOver or playhead");
        };
        let mut rooms = self.lock();
        let room = rooms.get_mut(key)?;
        let scope = room.members.get(&id)?.scope;
        if let Some(want) = v.get("drive").and_then(Value::as_bool) {
            if !want {
                if room.driver == Some(id) {
                    room.driver = None;
                    room.send_all(&json!({"driver": Value::Null}).to_string(), None);
                }
                return None;
            }
            if scope < Scope::Control {
                return refuse("driving the playhead needs a control token");
            }
            return match room.driver {
                None => {
                    room.driver = Some(id);
                    room.send_all(&json!({"driver": id}).to_string(), None);
                    None
                }
                Some(d) if d == id => None,
                Some(d) => {
                    if let Some(m) = room.members.get(&d) {
                        let _ = m.tx.try_send(json!({"driveRequested": id}).to_string());
                    }
                    refuse(&format!("member {d} drives; it was asked to hand over"))
                }
            };
        }
        if let Some(to) = v.get("handOver").and_then(Value::as_u64) {
            if room.driver != Some(id) {
                return refuse("only the driver hands over");
            }
            match room.members.get(&to) {
                Some(m) if m.scope >= Scope::Control => {
                    room.driver = Some(to);
                    room.send_all(&json!({"driver": to}).to_string(), None);
                    return None;
                }
                Some(_) => return refuse(&format!("member {to} has no control token")),
                None => return refuse(&format!("no member {to}")),
            }
        }
        if let Some(p) = v.get("playhead") {
            if room.driver != Some(id) {
                return refuse("only the driver moves the playhead");
            }
            let mut p = match checked_playhead(p) {
                Ok(p) => p,
                Err(e) => return refuse(&e),
            };
            p["by"] = json!(id);
            p["serverUnixMs"] = json!(now_ms());
            room.playhead = Some(p.clone());
            room.send_all(&json!({"playhead": p}).to_string(), Some(id));
            return None;
        }
        refuse("a JSON object with drive, handOver or playhead is needed")
    }
}

/// Serves one reviewer's socket until it closes.
pub(crate) async fn serve(app: Arc<App>, p: Principal, hash: String, mut socket: WebSocket) {
    let key = (p.tenant_id.clone(), hash.clone());
    let (id, mut rx, joined) = match app.reviews.join(&key, p.scope) {
        Ok(j) => j,
        Err(e) => {
            let _ = socket
                .send(Message::Text(json!({"refused": e}).to_string().into()))
                .await;
            return;
        }
    };
    // Leaves the room however this task ends (the socket closes, the task is dropped).
    let _member = Leave {
        app: app.clone(),
        key: key.clone(),
        id,
    };
    let markers = app
        .list_markers_unchecked(&p.tenant_id, &hash)
        .await
        .unwrap_or_default();
    let mut hello = joined;
    hello["markers"] = json!(markers);
    if socket
        .send(Message::Text(json!({"joined": hello}).to_string().into()))
        .await
        .is_ok()
    {
        relay(&app, &key, id, &mut socket, &mut rx).await;
    }
}

/// A member's place in its room, given up on drop.
struct Leave {
    app: Arc<App>,
    key: (String, String),
    id: u64,
}

impl Drop for Leave {
    fn drop(&mut self) {
        self.app.reviews.leave(&self.key, self.id);
    }
}

/// Member `id`'s loop: its messages handled, the room's messages written to it.
async fn relay(
    app: &App,
    key: &(String, String),
    id: u64,
    socket: &mut WebSocket,
    rx: &mut mpsc::Receiver<String>,
) {
    let (mut window, mut moves) = (Instant::now(), 0u32);
    // A member that sends nothing for `review_idle_s` (pongs count) is dropped; pings go
    // out three times in that span, so a live client that only listens stays.
    let idle = Duration::from_secs(u64::from(app.config.limits.review_idle_s));
    let mut ping = tokio::time::interval(idle / 3);
    ping.tick().await;
    let mut heard = Instant::now();
    loop {
        tokio::select! {
            out = rx.recv() => {
                let Some(text) = out else { return };
                if socket.send(Message::Text(text.into())).await.is_err() {
                    return;
                }
            }
            _ = ping.tick() => {
                if heard.elapsed() >= idle || socket.send(Message::Ping(Vec::new().into())).await.is_err() {
                    return;
                }
            }
            msg = socket.recv() => {
                heard = Instant::now();
                let text = match msg {
                    Some(Ok(Message::Text(t))) => t.to_string(),
                    Some(Ok(Message::Ping(_) | Message::Pong(_))) => continue,
                    _ => return,
                };
                if window.elapsed() >= Duration::from_secs(1) {
                    (window, moves) = (Instant::now(), 0);
                }
                moves += 1;
                let reply = if moves > MAX_MOVES_PER_S {
                    Some(json!({"refused": format!("at most {MAX_MOVES_PER_S} messages a second")}).to_string())
                } else {
                    app.reviews.handle(key, id, &text)
                };
                if let Some(r) = reply
                    && socket.send(Message::Text(r.into())).await.is_err()
                {
                    return;
                }
            }
        }
    }
}
