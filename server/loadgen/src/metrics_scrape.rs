//! The server's side of a measurement: its Prometheus `/metrics` (tick duration histogram,
//! drop and resync counters) and the CPU time of both processes, read at the start and the
//! end of a phase and differenced.

use std::time::Instant;

use crate::BoxError;
use crate::target::Target;

/// The server's tick duration histogram (seconds).
const TICK_HISTOGRAM: &str = "rigstream_tick_duration_seconds";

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

/// A phase between two readings.
pub struct Window {
    /// The reading at the start.
    pub before: Scrape,
    /// The reading at the end.
    pub after: Scrape,
}

impl Window {
    /// Wall seconds between the readings.
    pub fn seconds(&self) -> f64 {
        (self.after.at - self.before.at).as_secs_f64()
    }

    /// The q-quantile of the ticks in this phase, in milliseconds.
    pub fn tick_ms(&self, q: f64) -> f64 {
        let before = histogram(&self.before.metrics, TICK_HISTOGRAM);
        let after = histogram(&self.after.metrics, TICK_HISTOGRAM);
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

/// Cumulative histogram buckets of a Prometheus histogram: `(le, count)`.
fn histogram(metrics: &str, name: &str) -> Vec<(f64, f64)> {
    metrics
        .lines()
        .filter(|l| l.starts_with(&format!("{name}_bucket{{")))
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
            histogram(text, TICK_HISTOGRAM),
            vec![(0.001, 3.0), (f64::INFINITY, 5.0)]
        );
        assert_eq!(counter(text, "rigstream_resyncs_total"), 6.0);
    }
}
