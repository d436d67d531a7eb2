//! Prometheus metrics (`GET /metrics`): tick duration, scenes, characters, subscribers,
//! bytes and frames sent, frames dropped, resyncs, closes, control calls, journal commits,
//! renders; viewer budgets (each viewer's 1 s windows against its budget, characters per
//! tier, tier changes, refused views, chains encoded); per scene (labelled `scene` and `tenant`) the tick duration, characters and
//! subscribers; and the process's own (`process_*`, [`crate::process_metrics`]).
//!
//! Per-scene series are bounded: at most [`MAX_SCENE_SERIES`] scenes have their own labels
//! at once (the first to start); the others share `scene="_other", tenant="_other"`. A
//! scene's series are removed when it stops, which frees its place.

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

/// The most scenes with series of their own at once (see the module docs).
pub const MAX_SCENE_SERIES: usize = 64;

/// A scene's labels.
#[derive(Debug, Clone, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct SceneLabel {
    /// The scene id (or `_other` past [`MAX_SCENE_SERIES`]).
    pub scene: String,
    /// Its tenant (or `_other`).
    pub tenant: String,
}

/// A histogram of tick seconds (the buckets of every tick histogram).
fn tick_histogram() -> Histogram {
    Histogram::new(exponential_buckets(0.000_05, 1.25, 44))
}

/// A scene's own series, as its actor holds them.
#[derive(Debug, Clone)]
pub struct SceneMetrics {
    /// Its labels.
    pub label: SceneLabel,
    /// Seconds per tick of this scene.
    pub tick_seconds: Histogram,
    /// Its characters.
    pub characters: Gauge,
    /// Its open subscriptions.
    pub subscribers: Gauge,
}

/// A detail tier label (`docs/viewer-budgets.md`).
#[derive(Debug, Clone, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct TierLabel {
    /// `0` (finest) to `3`.
    pub tier: String,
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
    /// Chain frames encoded: one per due chain per tick, however many subscribers receive
    /// it, so `chains_encoded` against the viewers shows that encoding is per chain.
    pub chains_encoded: Counter,
    /// Per closed 1 s window of each viewer: bytes sent over its budget's bytes (a ratio, so
    /// one histogram serves every viewer and the cardinality stays bounded).
    pub viewer_window_ratio: Histogram,
    /// Characters viewers receive, per tier, summed over viewers as of their last refresh.
    pub viewer_characters: Family<TierLabel, Gauge>,
    /// Characters whose tier changed for a viewer (off to on, between tiers, on to off).
    pub viewer_tier_changes: Counter,
    /// View updates refused (bad field or too fast); the stream goes on.
    pub views_rejected: Counter,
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
    /// Seconds per tick, per scene.
    pub scene_tick_seconds: Family<SceneLabel, Histogram, fn() -> Histogram>,
    /// Characters, per scene.
    pub scene_characters: Family<SceneLabel, Gauge>,
    /// Open subscriptions, per scene.
    pub scene_subscribers: Family<SceneLabel, Gauge>,
    /// Scenes that have series of their own now.
    labelled: std::sync::Mutex<std::collections::HashSet<String>>,
    /// Server-rendered frames, by result status.
    pub renders: Family<StatusLabel, Counter>,
    /// Seconds per server-rendered frame (scene state, upload, draw, encode).
    pub render_seconds: Histogram,
    /// Restarts whose replayed digest differed from the snapshot (should stay 0).
    pub replay_mismatches: Counter,
    /// Scenes restored from a state snapshot at start (instead of replayed from the start).
    pub state_restores: Counter,
    /// Scenes whose stored state could not be restored at start (listed damaged until
    /// deleted).
    pub scenes_damaged: Gauge,
    /// Scenes this process stopped because another process took their lease (shared store).
    pub lease_step_downs: Counter,
    /// Stored scenes not started here because another process holds their lease.
    pub scenes_held_elsewhere: Gauge,
    /// Cluster messages dropped on arrival (truncated, another tenant or scene, another
    /// version), by reason: never applied, never sent to a client.
    pub cluster_dropped: Family<ReasonLabel, Counter>,
    /// Subscriptions an edge moved to a scene's new owner (or through another bus node).
    pub cluster_resubscribes: Counter,
    /// Calls an edge forwarded to the owning sim, and calls a sim answered.
    pub cluster_calls: Family<ReasonLabel, Counter>,
    /// Placement passes that could not read the shared store (a sim takes no scenes then).
    pub cluster_store_errors: Counter,
    /// Ticks computed at start to bring scenes to their stored tick (journal replay after
    /// the state snapshot, or from tick 0 without one).
    pub replayed_ticks: Counter,
}

impl Default for Metrics {
    #[expect(
        clippy::too_many_lines,
        reason = "one line per metric: the registry reads as the list of what is exported"
    )]
    fn default() -> Self {
        let mut root = Registry::default();
        root.register_collector(Box::new(crate::process_metrics::ProcessCollector));
        let m = Metrics {
            tick_seconds: tick_histogram(),
            tick_overruns: Counter::default(),
            scenes: Gauge::default(),
            characters: Gauge::default(),
            subscribers: Family::default(),
            bytes_sent: Family::default(),
            frames_sent: Counter::default(),
            frames_built: Counter::default(),
            evaluated_characters: Counter::default(),
            chains_encoded: Counter::default(),
            viewer_window_ratio: Histogram::new([
                0.25, 0.5, 0.8, 0.9, 0.95, 1.0, 1.05, 1.1, 1.25, 1.5, 2.0,
            ]),
            viewer_characters: Family::default(),
            viewer_tier_changes: Counter::default(),
            views_rejected: Counter::default(),
            frames_dropped: Counter::default(),
            resyncs: Counter::default(),
            closed: Family::default(),
            control_calls: Family::default(),
            journal_commit_seconds: Histogram::new(exponential_buckets(0.000_1, 2.0, 14)),
            scene_tick_seconds: Family::new_with_constructor(tick_histogram),
            scene_characters: Family::default(),
            scene_subscribers: Family::default(),
            labelled: Default::default(),
            renders: Family::default(),
            render_seconds: Histogram::new(exponential_buckets(0.001, 2.0, 14)),
            replay_mismatches: Counter::default(),
            state_restores: Counter::default(),
            scenes_damaged: Gauge::default(),
            lease_step_downs: Counter::default(),
            scenes_held_elsewhere: Gauge::default(),
            cluster_dropped: Family::default(),
            cluster_resubscribes: Counter::default(),
            cluster_calls: Family::default(),
            cluster_store_errors: Counter::default(),
            replayed_ticks: Counter::default(),
            registry: Registry::default(),
        };
        let registry = root.sub_registry_with_prefix("rigstream");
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
            "chains_encoded", "Chain frames encoded (one per due chain per tick, shared by its viewers)", chains_encoded;
            "viewer_window_bytes_ratio", "Per viewer 1 s window: bytes sent over the budget's bytes", viewer_window_ratio;
            "viewer_characters", "Characters viewers receive, per tier (summed over viewers)", viewer_characters;
            "viewer_tier_changes", "Characters whose tier changed for a viewer", viewer_tier_changes;
            "views_rejected", "View updates refused (bad field or too fast)", views_rejected;
            "evaluated_characters", "Character poses evaluated (unwatched ones no rule reads are skipped)", evaluated_characters;
            "resyncs", "Keyframe resyncs sent", resyncs;
            "subscribers_closed", "Subscriptions closed by the server, by reason", closed;
            "control_calls", "Control calls by result", control_calls;
            "journal_commit_seconds", "Seconds from accepting a command to its journal commit", journal_commit_seconds;
            "replay_mismatches", "Restarts whose replayed digest differed from the snapshot", replay_mismatches;
            "state_snapshot_restores", "Scenes restored from a state snapshot at start", state_restores;
            "scenes_damaged", "Scenes whose stored state could not be restored (listed damaged)", scenes_damaged;
            "lease_step_downs", "Scenes stopped here because another process took their lease", lease_step_downs;
            "scenes_held_elsewhere", "Stored scenes not started here: another process holds their lease", scenes_held_elsewhere;
            "cluster_dropped", "Cluster bus messages dropped on arrival, by reason", cluster_dropped;
            "cluster_resubscribes", "Subscriptions an edge moved to a scene's new owner", cluster_resubscribes;
            "cluster_calls", "Calls forwarded (edge) or answered (sim) over the cluster bus, by kind", cluster_calls;
            "cluster_store_errors", "Placement passes that could not read the shared store", cluster_store_errors;
            "replayed_ticks", "Ticks computed at start to bring scenes to their stored tick", replayed_ticks;
            "scene_tick_duration_seconds", "Seconds per tick of one scene", scene_tick_seconds;
            "scene_characters", "Characters of one scene", scene_characters;
            "scene_subscribers", "Open subscriptions of one scene", scene_subscribers;
            "renders", "Server-rendered frames by result", renders;
            "render_duration_seconds", "Seconds per server-rendered frame", render_seconds;
        }
        Metrics {
            registry: root,
            ..m
        }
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

    /// The gauge of viewers' characters in `tier`.
    pub fn viewer_characters_in(&self, tier: usize) -> Gauge {
        self.viewer_characters
            .get_or_create(&TierLabel {
                tier: tier.to_string(),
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

    /// The series of scene `scene` of tenant `tenant` (shared `_other` ones past
    /// [`MAX_SCENE_SERIES`] scenes).
    pub fn scene(&self, scene: &str, tenant: &str) -> SceneMetrics {
        let mut labelled = self
            .labelled
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        let own = labelled.contains(scene) || labelled.len() < MAX_SCENE_SERIES;
        let label = if own {
            labelled.insert(scene.to_owned());
            SceneLabel {
                scene: scene.into(),
                tenant: tenant.into(),
            }
        } else {
            SceneLabel {
                scene: "_other".into(),
                tenant: "_other".into(),
            }
        };
        SceneMetrics {
            tick_seconds: self.scene_tick_seconds.get_or_create(&label).clone(),
            characters: self.scene_characters.get_or_create(&label).clone(),
            subscribers: self.scene_subscribers.get_or_create(&label).clone(),
            label,
        }
    }

    /// Removes a stopped scene's series and frees its place (shared `_other` series stay).
    pub fn forget_scene(&self, m: &SceneMetrics) {
        if m.label.scene == "_other" {
            m.characters.set(0);
            m.subscribers.set(0);
            return;
        }
        self.scene_tick_seconds.remove(&m.label);
        self.scene_characters.remove(&m.label);
        self.scene_subscribers.remove(&m.label);
        self.labelled
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .remove(&m.label.scene);
    }

    /// Counts a server-rendered frame by its result and times it.
    pub fn count_render(&self, status: &str, seconds: f64) {
        self.renders
            .get_or_create(&StatusLabel {
                status: status.into(),
            })
            .inc();
        self.render_seconds.observe(seconds);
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scene_series_are_capped_then_shared_and_freed_when_a_scene_stops() {
        let m = Metrics::default();
        let scenes: Vec<SceneMetrics> = (0..MAX_SCENE_SERIES)
            .map(|i| m.scene(&format!("s{i}"), "t"))
            .collect();
        assert!(scenes.iter().all(|s| s.label.scene != "_other"));
        let extra = m.scene("late", "t");
        assert_eq!(extra.label.scene, "_other", "past the cap");
        extra.tick_seconds.observe(0.01);
        m.forget_scene(&scenes[0]);
        assert_eq!(m.scene("later", "t2").label.scene, "later", "a freed place");
        let text = m.render();
        assert!(
            !text.contains("scene=\"s0\""),
            "a stopped scene's series are gone"
        );
        assert!(text.contains("scene=\"later\",tenant=\"t2\""), "{text}");
        assert!(text.contains(
            "rigstream_scene_tick_duration_seconds_count{scene=\"_other\",tenant=\"_other\"} 1"
        ));
    }

    #[test]
    fn renders_are_counted_by_status_and_timed() {
        let m = Metrics::default();
        m.count_render("OK", 0.05);
        m.count_render("UNAVAILABLE", 0.001);
        let text = m.render();
        assert!(
            text.contains("rigstream_renders_total{status=\"OK\"} 1"),
            "{text}"
        );
        assert!(text.contains("rigstream_renders_total{status=\"UNAVAILABLE\"} 1"));
        assert!(text.contains("rigstream_render_duration_seconds_count 2"));
        assert!(
            text.contains("process_cpu_seconds_total"),
            "unprefixed process metrics"
        );
    }
}
