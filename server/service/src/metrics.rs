//! Prometheus metrics (`GET /metrics`): tick duration, scenes, characters, subscribers,
//! bytes and frames sent, frames dropped, resyncs, closes, control calls, journal commits.

use prometheus_client::encoding::EncodeLabelSet;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::histogram::{Histogram, exponential_buckets};
use prometheus_client::registry::Registry;

/// A transport label.
#[derive(Debug, Clone, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct TransportLabel {
    /// `grpc` or `ws`.
    pub transport: String,
}

/// A reason label.
#[derive(Debug, Clone, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct ReasonLabel {
    /// Why.
    pub reason: String,
}

/// A status label.
#[derive(Debug, Clone, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct StatusLabel {
    /// gRPC status name (`OK`, `NOT_FOUND`, …).
    pub status: String,
}

/// Every metric.
#[derive(Debug)]
pub struct Metrics {
    registry: Registry,
    /// Seconds per scene tick (simulate, encode, fan out).
    pub tick_seconds: Histogram,
    /// Ticks that ran later than a whole tick period behind their schedule.
    pub tick_overruns: Counter,
    /// Live scenes.
    pub scenes: Gauge,
    /// Characters over all scenes.
    pub characters: Gauge,
    /// Open subscriptions.
    pub subscribers: Family<TransportLabel, Gauge>,
    /// Bytes written to subscribers (encoded messages).
    pub bytes_sent: Family<TransportLabel, Counter>,
    /// Frames queued to subscribers.
    pub frames_sent: Counter,
    /// Frames built: one per distinct frame of a tick (subscribers with equal members share
    /// one), so `frames_sent / frames_built` is the sharing.
    pub frames_built: Counter,
    /// Character poses evaluated, over every tick (a character no subscriber watches and no
    /// rule reads is skipped).
    pub evaluated_characters: Counter,
    /// Frames a slow subscriber skipped.
    pub frames_dropped: Counter,
    /// Keyframe resyncs sent (after skipping or on request).
    pub resyncs: Counter,
    /// Subscriptions the server closed, by reason.
    pub closed: Family<ReasonLabel, Counter>,
    /// Control calls, by result.
    pub control_calls: Family<StatusLabel, Counter>,
    /// Seconds from accepting a command to its journal commit.
    pub journal_commit_seconds: Histogram,
    /// Restarts whose replayed digest differed from the snapshot (should stay 0).
    pub replay_mismatches: Counter,
    /// Scenes restored from a state snapshot at start (instead of replayed from the start).
    pub state_restores: Counter,
}

impl Default for Metrics {
    fn default() -> Self {
        let mut registry = Registry::with_prefix("rigstream");
        let m = Metrics {
            tick_seconds: Histogram::new(exponential_buckets(0.000_05, 1.25, 44)),
            tick_overruns: Counter::default(),
            scenes: Gauge::default(),
            characters: Gauge::default(),
            subscribers: Family::default(),
            bytes_sent: Family::default(),
            frames_sent: Counter::default(),
            frames_built: Counter::default(),
            evaluated_characters: Counter::default(),
            frames_dropped: Counter::default(),
            resyncs: Counter::default(),
            closed: Family::default(),
            control_calls: Family::default(),
            journal_commit_seconds: Histogram::new(exponential_buckets(0.000_1, 2.0, 14)),
            replay_mismatches: Counter::default(),
            state_restores: Counter::default(),
            registry: Registry::default(),
        };
        // (name, help, metric): one line per metric.
        macro_rules! register {
            ($($name:literal, $help:literal, $field:ident;)*) => {
                $(registry.register($name, $help, m.$field.clone());)*
            };
        }
        register! {
            "tick_duration_seconds", "Seconds per scene tick (simulate, encode, fan out)", tick_seconds;
            "tick_overruns", "Ticks that started a whole period late", tick_overruns;
            "scenes", "Live scenes", scenes;
            "characters", "Characters over all scenes", characters;
            "subscribers", "Open subscriptions", subscribers;
            "bytes_sent", "Bytes written to subscribers", bytes_sent;
            "frames_sent", "Frames queued to subscribers", frames_sent;
            "frames_built", "Distinct frames built (subscribers with equal members share one)", frames_built;
            "frames_dropped", "Frames slow subscribers skipped", frames_dropped;
            "evaluated_characters", "Character poses evaluated (unwatched ones no rule reads are skipped)", evaluated_characters;
            "resyncs", "Keyframe resyncs sent", resyncs;
            "subscribers_closed", "Subscriptions closed by the server, by reason", closed;
            "control_calls", "Control calls by result", control_calls;
            "journal_commit_seconds", "Seconds from accepting a command to its journal commit", journal_commit_seconds;
            "replay_mismatches", "Restarts whose replayed digest differed from the snapshot", replay_mismatches;
            "state_snapshot_restores", "Scenes restored from a state snapshot at start", state_restores;
        }
        Metrics { registry, ..m }
    }
}

impl Metrics {
    /// The Prometheus text exposition.
    pub fn render(&self) -> String {
        let mut out = String::new();
        if prometheus_client::encoding::text::encode(&mut out, &self.registry).is_err() {
            out.clear();
        }
        out
    }

    /// The subscriber gauge of a transport.
    pub fn subscribers_of(&self, transport: &str) -> Gauge {
        self.subscribers
            .get_or_create(&TransportLabel {
                transport: transport.into(),
            })
            .clone()
    }

    /// The bytes counter of a transport.
    pub fn bytes_of(&self, transport: &str) -> Counter {
        self.bytes_sent
            .get_or_create(&TransportLabel {
                transport: transport.into(),
            })
            .clone()
    }

    /// Counts a close.
    pub fn count_close(&self, reason: &str) {
        self.closed
            .get_or_create(&ReasonLabel {
                reason: reason.into(),
            })
            .inc();
    }

    /// Counts a control call's result.
    pub fn count_call(&self, status: &str) {
        self.control_calls
            .get_or_create(&StatusLabel {
                status: status.into(),
            })
            .inc();
    }
}
