//! The server's side of a measurement: its Prometheus `/metrics` (tick duration histogram,
//! drop and resync counters) and the CPU time of both processes, read at the start and the
//! end of a phase and differenced.

use std::time::Instant;

use crate::BoxError;
use crate::target::Target;

/// The server's tick duration histogram over every scene (seconds): what a server without
/// per-scene series, or a scene past their cap, is measured by.
const TICK_HISTOGRAM: &str = "rigstream_tick_duration_seconds";

/// One scene's tick duration histogram, labelled `scene` and `tenant`.
const SCENE_TICK_HISTOGRAM: &str = "rigstream_scene_tick_duration_seconds";

/// One reading: the server's metrics and both processes' CPU time at one instant.
pub struct Scrape {
    /// The Prometheus text of `/metrics`.
    metrics: String,
    /// The server's CPU seconds so far (unknown without its pid).
    server_cpu: Option<f64>,
    /// When the reading was taken (after the metrics came back).
    at: Instant,
    /// This process's CPU seconds so far.
    own_cpu: Option<f64>,
}

impl Scrape {
    /// Reads the server's metrics, then both processes' CPU time.
    pub async fn take(t: &Target) -> Result<Self, BoxError> {
        let metrics = t.metrics().await?;
        let server_cpu = t.pid.and_then(cpu_seconds);
        let at = Instant::now();
        let own_cpu = cpu_seconds(std::process::id());
        Ok(Self {
            metrics,
            server_cpu,
            at,
            own_cpu,
        })
    }
}

impl Scrape {
    /// A counter or gauge of this reading, summed over its label sets (0 when absent).
    pub fn value(&self, name: &str) -> f64 {
        counter(&self.metrics, name)
    }
}

/// A phase between two readings of one scene's run.
pub struct Window {
    /// The reading at the start.
    pub before: Scrape,
    /// The reading at the end.
    pub after: Scrape,
    /// The scene under test (its own tick histogram, so other scenes do not dilute it).
    pub scene: String,
}

impl Window {
    /// Wall seconds between the readings.
    pub fn seconds(&self) -> f64 {
        (self.after.at - self.before.at).as_secs_f64()
    }

    /// The q-quantile of the ticks in this phase, in milliseconds.
    /// The scene's own histogram where the server has it, else the server-wide one.
    pub fn tick_ms(&self, q: f64) -> f64 {
        let label = format!("scene=\"{}\"", self.scene);
        let mine = |m: &str| histogram(m, SCENE_TICK_HISTOGRAM, Some(&label));
        let (mut before, mut after) = (mine(&self.before.metrics), mine(&self.after.metrics));
        if after.is_empty() {
            before = histogram(&self.before.metrics, TICK_HISTOGRAM, None);
            after = histogram(&self.after.metrics, TICK_HISTOGRAM, None);
        }
        quantile(&before, &after, q) * 1e3
    }

    /// How much a counter of the server grew in this phase.
    pub fn counter_delta(&self, name: &str) -> f64 {
        counter(&self.after.metrics, name) - counter(&self.before.metrics, name)
    }

    /// The server's CPU use in cores (unknown without its pid).
    pub fn server_cpu_cores(&self) -> Option<f64> {
        self.cores(self.before.server_cpu, self.after.server_cpu)
    }

    /// This process's CPU use in cores.
    pub fn own_cpu_cores(&self) -> Option<f64> {
        self.cores(self.before.own_cpu, self.after.own_cpu)
    }

    /// CPU seconds spent in the phase over its wall seconds.
    fn cores(&self, before: Option<f64>, after: Option<f64>) -> Option<f64> {
        let secs = self.seconds();
        before.zip(after).map(|(a, b)| (b - a) / secs)
    }
}

/// Cumulative histogram buckets of a Prometheus histogram: `(le, count)`, of the series
/// whose labels hold `label` (`key="value"`) when one is given.
fn histogram(metrics: &str, name: &str, label: Option<&str>) -> Vec<(f64, f64)> {
    metrics
        .lines()
        .filter(|l| l.starts_with(&format!("{name}_bucket{{")))
        .filter(|l| label.is_none_or(|want| l.contains(want)))
        .filter_map(|l| {
            let le = l.split("le=\"").nth(1)?.split('"').next()?;
            let le = if le == "+Inf" {
                f64::INFINITY
            } else {
                le.parse().ok()?
            };
            Some((le, l.rsplit(' ').next()?.parse().ok()?))
        })
        .collect()
}

/// A counter's value summed over its label sets.
fn counter(metrics: &str, name: &str) -> f64 {
    metrics
        .lines()
        .filter(|l| !l.starts_with('#'))
        .filter(|l| l.split(['{', ' ']).next() == Some(name))
        .filter_map(|l| l.rsplit(' ').next()?.parse::<f64>().ok())
        .sum()
}

/// The q-quantile of the difference of two cumulative histograms (linear inside a bucket).
fn quantile(before: &[(f64, f64)], after: &[(f64, f64)], q: f64) -> f64 {
    let d: Vec<(f64, f64)> = after
        .iter()
        .map(|&(le, c)| {
            (
                le,
                c - before.iter().find(|b| b.0 == le).map_or(0.0, |b| b.1),
            )
        })
        .collect();
    let total = d.last().map_or(0.0, |x| x.1);
    if total <= 0.0 {
        return 0.0;
    }
    let want = q * total;
    let mut lo = (0.0, 0.0);
    for &(le, c) in &d {
        if c >= want {
            if le.is_infinite() {
                return lo.0;
            }
            let f = if c > lo.1 {
                (want - lo.1) / (c - lo.1)
            } else {
                1.0
            };
            return lo.0 + f * (le - lo.0);
        }
        lo = (le, c);
    }
    lo.0
}

/// Seconds of CPU a process used so far (user + system, at 100 clock ticks a second).
fn cpu_seconds(pid: u32) -> Option<f64> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let rest = s.rsplit(')').next()?;
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_interpolate_inside_buckets() {
        let before = vec![(0.001, 0.0), (0.002, 0.0), (f64::INFINITY, 0.0)];
        let after = vec![(0.001, 50.0), (0.002, 100.0), (f64::INFINITY, 100.0)];
        assert!((quantile(&before, &after, 0.5) - 0.001).abs() < 1e-12);
        assert!((quantile(&before, &after, 0.75) - 0.0015).abs() < 1e-12);
    }

    #[test]
    fn histograms_and_counters_read_the_prometheus_text() {
        let text = "# TYPE rigstream_tick_duration_seconds histogram\n\
            rigstream_tick_duration_seconds_bucket{le=\"0.001\"} 3\n\
            rigstream_tick_duration_seconds_bucket{le=\"+Inf\"} 5\n\
            rigstream_tick_duration_seconds_count 5\n\
            rigstream_resyncs_total{scene=\"a\"} 2\n\
            rigstream_resyncs_total{scene=\"b\"} 4\n\
            rigstream_resyncs_total_other 100\n";
        assert_eq!(
            histogram(text, TICK_HISTOGRAM, None),
            vec![(0.001, 3.0), (f64::INFINITY, 5.0)]
        );
        assert_eq!(counter(text, "rigstream_resyncs_total"), 6.0);
    }

    #[test]
    fn the_tick_quantile_reads_the_scene_s_own_series_and_falls_back_to_the_server_s() {
        let reading = |text: &str| Scrape {
            metrics: text.to_owned(),
            server_cpu: None,
            at: Instant::now(),
            own_cpu: None,
        };
        let text = |mine: u32, other: u32| {
            format!(
                "rigstream_tick_duration_seconds_bucket{{le=\"0.001\"}} {}\n\
                 rigstream_tick_duration_seconds_bucket{{le=\"+Inf\"}} {}\n\
                 rigstream_scene_tick_duration_seconds_bucket{{scene=\"a\",tenant=\"t\",le=\"0.001\"}} 0\n\
                 rigstream_scene_tick_duration_seconds_bucket{{scene=\"a\",tenant=\"t\",le=\"0.01\"}} {mine}\n\
                 rigstream_scene_tick_duration_seconds_bucket{{scene=\"a\",tenant=\"t\",le=\"+Inf\"}} {mine}\n\
                 rigstream_scene_tick_duration_seconds_bucket{{scene=\"b\",tenant=\"t\",le=\"0.001\"}} {other}\n\
                 rigstream_scene_tick_duration_seconds_bucket{{scene=\"b\",tenant=\"t\",le=\"+Inf\"}} {other}\n",
                mine + other,
                mine + other
            )
        };
        let w = |scene: &str| Window {
            before: reading(&text(0, 0)),
            after: reading(&text(10, 1000)),
            scene: scene.into(),
        };
        // Scene a's ticks all fell in (1, 10] ms, though scene b's thousand fast ticks
        // dominate the server-wide histogram.
        let p50 = w("a").tick_ms(0.5);
        assert!(p50 > 1.0 && p50 <= 10.0, "{p50}");
        // A scene without series of its own (past the cap): the server-wide histogram.
        assert!(w("z").tick_ms(0.5) <= 1.0);
    }
}
