//! Connections before any protocol: a cap per client address and in total (HTTP and gRPC
//! together), the HTTP refusal written when a cap is reached, and the gRPC connection's
//! idle timeout (no byte from the client for `grpc_idle_timeout_s` closes it).

use std::collections::HashMap;
use std::net::IpAddr;
use std::pin::Pin;
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll};
use std::time::Duration;

use tokio::io::{AsyncRead, AsyncWrite, AsyncWriteExt, ReadBuf};
use tokio::net::TcpStream;

use crate::config::Limits;

/// Which cap refused a connection.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refusal {
    /// The client's address holds `max_connections_per_address` already.
    Address,
    /// The server holds `max_connections` already.
    Total,
}

impl Refusal {
    /// The reason, as the refusal's message says it.
    pub fn message(self) -> &'static str {
        match self {
            Refusal::Address => {
                "too many open connections from this address; close idle ones or reuse them"
            }
            Refusal::Total => "the server holds its maximum of open connections; retry later",
        }
    }
}

#[derive(Debug, Default)]
struct Counts {
    total: usize,
    by_address: HashMap<IpAddr, usize>,
}

/// Refused connections answered at once, at most: past it a refused connection is closed
/// unanswered, so a burst of refused clients cannot use up the descriptors that the total
/// cap leaves spare (64 of the open-file limit, [`ConnectionLimiter::new`]).
pub const MAX_REFUSALS_IN_FLIGHT: usize = 16;

/// The open connections, counted per address and in total.
#[derive(Debug)]
pub struct ConnectionLimiter {
    per_address: usize,
    total: usize,
    counts: Mutex<Counts>,
    refusing: std::sync::atomic::AtomicUsize,
}

/// A refusal being answered ([`ConnectionLimiter::refusal_slot`]); dropping it frees its place.
#[derive(Debug)]
pub struct RefusalSlot {
    limiter: Arc<ConnectionLimiter>,
}

impl Drop for RefusalSlot {
    fn drop(&mut self) {
        self.limiter
            .refusing
            .fetch_sub(1, std::sync::atomic::Ordering::Relaxed);
    }
}

/// One admitted connection; dropping it frees its place.
#[derive(Debug)]
pub struct ConnectionPermit {
    limiter: Arc<ConnectionLimiter>,
    ip: IpAddr,
}

impl ConnectionLimiter {
    /// From the limits, with the total lowered to fit the process's open-file limit (less
    /// 64 descriptors for the store, the assets and the listeners).
    pub fn new(limits: &Limits) -> Arc<ConnectionLimiter> {
        let mut total = limits.max_connections;
        if let Some(files) = open_file_limit() {
            let fit = files.saturating_sub(64).max(1);
            if fit < total {
                tracing::warn!(
                    "the open-file limit is {files}: at most {fit} connections at once \
                     (limits.max_connections is {total}; raise `ulimit -n` for more)"
                );
                total = fit;
            }
        }
        Arc::new(ConnectionLimiter {
            per_address: limits.max_connections_per_address,
            total,
            counts: Mutex::new(Counts::default()),
            refusing: std::sync::atomic::AtomicUsize::new(0),
        })
    }

    /// A place to answer a refused connection with its 503, or `None` when
    /// [`MAX_REFUSALS_IN_FLIGHT`] refusals are being answered already (then close it at once).
    pub fn refusal_slot(self: &Arc<Self>) -> Option<RefusalSlot> {
        use std::sync::atomic::Ordering;
        let before = self.refusing.fetch_add(1, Ordering::Relaxed);
        let slot = RefusalSlot {
            limiter: self.clone(),
        };
        (before < MAX_REFUSALS_IN_FLIGHT).then_some(slot)
    }

    /// Admits a connection from `ip`, or says which cap refuses it.
    ///
    /// # Errors
    /// The [`Refusal`].
    pub fn admit(self: &Arc<Self>, ip: IpAddr) -> Result<ConnectionPermit, Refusal> {
        let mut c = self
            .counts
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        if c.total >= self.total {
            return Err(Refusal::Total);
        }
        let n = c.by_address.entry(ip).or_insert(0);
        if *n >= self.per_address {
            return Err(Refusal::Address);
        }
        *n += 1;
        c.total += 1;
        Ok(ConnectionPermit {
            limiter: self.clone(),
            ip,
        })
    }

    /// Open connections now.
    pub fn open(&self) -> usize {
        self.counts
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .total
    }
}

impl Drop for ConnectionPermit {
    fn drop(&mut self) {
        let mut c = self
            .limiter
            .counts
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        c.total = c.total.saturating_sub(1);
        if let Some(n) = c.by_address.get_mut(&self.ip) {
            *n -= 1;
            if *n == 0 {
                c.by_address.remove(&self.ip);
            }
        }
    }
}

/// The soft `RLIMIT_NOFILE`, read from `/proc/self/limits` (Linux; `None` elsewhere or
/// when unlimited).
fn open_file_limit() -> Option<usize> {
    let text = std::fs::read_to_string("/proc/self/limits").ok()?;
    let line = text.lines().find(|l| l.starts_with("Max open files"))?;
    line.split_whitespace().nth(3)?.parse().ok()
}

/// Answers a refused HTTP connection with a 503 in the one JSON error shape and closes it
/// (within a second, so a refused client cannot hold the task).
pub async fn refuse_http(mut tcp: TcpStream, why: Refusal) {
    let body = serde_json::json!({
        "error": {"code": 503, "status": "UNAVAILABLE", "message": why.message()}
    })
    .to_string();
    let reply = format!(
        "HTTP/1.1 503 Service Unavailable\r\ncontent-type: application/json\r\n\
         retry-after: 1\r\nconnection: close\r\ncontent-length: {}\r\n\r\n{body}",
        body.len()
    );
    let _ = tokio::time::timeout(Duration::from_secs(1), async {
        let _ = tcp.write_all(reply.as_bytes()).await;
        let _ = tcp.shutdown().await;
    })
    .await;
}

/// An admitted connection: its place under the caps (held by the stream, so an upgraded
/// WebSocket keeps counting), and for gRPC a read deadline moved on by every byte the client
/// sends: a client that sends nothing for the idle timeout (no request, no ping answer)
/// reads as a timed-out socket, and the server closes it.
#[derive(Debug)]
pub struct GuardedStream<I> {
    io: I,
    _permit: ConnectionPermit,
    idle: Option<(Duration, Pin<Box<tokio::time::Sleep>>)>,
}

impl<I> GuardedStream<I> {
    /// Wraps an admitted connection; `idle` closes it after that long without a byte read.
    pub fn new(io: I, permit: ConnectionPermit, idle: Option<Duration>) -> GuardedStream<I> {
        GuardedStream {
            io,
            _permit: permit,
            idle: idle.map(|d| (d, Box::pin(tokio::time::sleep(d)))),
        }
    }
}

impl<I: AsyncRead + Unpin> AsyncRead for GuardedStream<I> {
    fn poll_read(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<std::io::Result<()>> {
        let before = buf.filled().len();
        let this = &mut *self;
        match Pin::new(&mut this.io).poll_read(cx, buf) {
            Poll::Ready(Ok(())) => {
                if let Some((d, deadline)) = &mut this.idle
                    && buf.filled().len() > before
                {
                    deadline.as_mut().reset(tokio::time::Instant::now() + *d);
                }
                Poll::Ready(Ok(()))
            }
            Poll::Pending => {
                let timed_out = this
                    .idle
                    .as_mut()
                    .is_some_and(|(_, deadline)| deadline.as_mut().poll(cx).is_ready());
                if timed_out {
                    Poll::Ready(Err(std::io::Error::new(
                        std::io::ErrorKind::TimedOut,
                        "no byte from the client within grpc_idle_timeout_s",
                    )))
                } else {
                    Poll::Pending
                }
            }
            other => other,
        }
    }
}

impl<I: AsyncWrite + Unpin> AsyncWrite for GuardedStream<I> {
    fn poll_write(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<std::io::Result<usize>> {
        Pin::new(&mut self.io).poll_write(cx, buf)
    }

    fn poll_write_vectored(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[std::io::IoSlice<'_>],
    ) -> Poll<std::io::Result<usize>> {
        Pin::new(&mut self.io).poll_write_vectored(cx, bufs)
    }

    fn is_write_vectored(&self) -> bool {
        self.io.is_write_vectored()
    }

    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.io).poll_flush(cx)
    }

    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.io).poll_shutdown(cx)
    }
}

impl tonic::transport::server::Connected for GuardedStream<TcpStream> {
    type ConnectInfo = tonic::transport::server::TcpConnectInfo;

    fn connect_info(&self) -> Self::ConnectInfo {
        self.io.connect_info()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_address_gets_its_cap_and_the_place_comes_back_on_drop() {
        let limits = Limits {
            max_connections_per_address: 2,
            max_connections: 3,
            ..Limits::default()
        };
        let l = ConnectionLimiter::new(&limits);
        let a: IpAddr = "10.0.0.1".parse().unwrap();
        let b: IpAddr = "10.0.0.2".parse().unwrap();
        let p1 = l.admit(a).unwrap();
        let _p2 = l.admit(a).unwrap();
        assert_eq!(l.admit(a).unwrap_err(), Refusal::Address);
        let _p3 = l.admit(b).unwrap();
        assert_eq!(l.admit(b).unwrap_err(), Refusal::Total);
        drop(p1);
        assert_eq!(l.open(), 2);
        l.admit(a).unwrap();
    }

    #[test]
    fn refusals_answered_at_once_are_capped_and_their_places_come_back() {
        let l = ConnectionLimiter::new(&Limits::default());
        let slots: Vec<RefusalSlot> = (0..MAX_REFUSALS_IN_FLIGHT)
            .map(|_| l.refusal_slot().expect("a place"))
            .collect();
        assert!(
            l.refusal_slot().is_none(),
            "past the cap: closed unanswered"
        );
        assert!(l.refusal_slot().is_none());
        drop(slots);
        assert!(
            l.refusal_slot().is_some(),
            "places come back when refusals end"
        );
    }
}
