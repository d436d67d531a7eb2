//! Pass/fail thresholds on a run's summary (`--threshold 'tick_p99_ms<16.7'`): the
//! expressions, the metrics they may name, and the check of every run against them.

use std::fmt;

use serde::Serialize;

use crate::report::RunSummary;
use crate::soak::SoakSummary;

/// A metric a threshold may name: its name and its value in a run's summary (`None` when the
/// run could not measure it, e.g. the server's CPU without its pid).
type Metric = (&'static str, fn(&RunSummary) -> Option<f64>);

/// Every metric a threshold may name, in the summary's order.
const METRICS: [Metric; 31] = [
    ("seconds", |r| Some(r.seconds)),
    ("decoded_subscribers", |r| {
        Some(r.decoded_subscribers as f64)
    }),
    ("idle_tick_p50_ms", |r| Some(r.idle_tick_p50_ms)),
    ("idle_tick_p99_ms", |r| Some(r.idle_tick_p99_ms)),
    ("idle_server_cpu_cores", |r| r.idle_server_cpu_cores),
    ("tick_p50_ms", |r| Some(r.tick_p50_ms)),
    ("tick_p99_ms", |r| Some(r.tick_p99_ms)),
    ("latency_p50_ms", |r| Some(r.latency_p50_ms)),
    ("latency_p99_ms", |r| Some(r.latency_p99_ms)),
    ("latency_max_ms", |r| Some(r.latency_max_ms)),
    ("frames_per_s", |r| Some(r.frames_per_s)),
    ("bytes_per_s", |r| Some(r.bytes_per_s)),
    ("expected_frames_per_s", |r| Some(r.expected_frames_per_s)),
    ("frames_ratio", |r| Some(r.frames_ratio)),
    ("skipped_ticks", |r| Some(r.skipped_ticks as f64)),
    ("resyncs", |r| Some(r.resyncs as f64)),
    ("server_frames_dropped", |r| Some(r.server_frames_dropped)),
    ("server_resyncs", |r| Some(r.server_resyncs)),
    ("server_frames_built_per_s", |r| {
        Some(r.server_frames_built_per_s)
    }),
    ("server_frames_sent_per_s", |r| {
        Some(r.server_frames_sent_per_s)
    }),
    ("errors", |r| Some(r.errors as f64)),
    ("decoded_frames", |r| Some(r.decoded_frames as f64)),
    ("server_cpu_cores", |r| r.server_cpu_cores),
    ("loadgen_cpu_cores", |r| r.loadgen_cpu_cores),
    ("view_window_ratio_p99", |r| {
        r.views.as_ref().and_then(|v| v.window_ratio_p99)
    }),
    ("view_window_ratio_max", |r| {
        r.views.as_ref().and_then(|v| v.window_ratio_max)
    }),
    ("view_window_ratio_p1", |r| {
        r.views.as_ref().and_then(|v| v.window_ratio_p1)
    }),
    ("displayed_error_px_p99", |r| {
        r.views.as_ref().map(|v| v.displayed.error_px_p99)
    }),
    ("displayed_error_px_max", |r| {
        r.views.as_ref().map(|v| v.displayed.error_px_max)
    }),
    ("nearest_at_60hz_share", |r| {
        r.views.as_ref().map(|v| v.displayed.nearest_at_60hz_share)
    }),
    ("within_1px_mean", |r| {
        r.views.as_ref().map(|v| v.displayed.within_1px_mean)
    }),
];

/// A metric only a soak has: its name and its value in the soak's summary.
type SoakMetric = (&'static str, fn(&SoakSummary) -> Option<f64>);

/// Every metric only a soak (`--soak`) has, in the summary's order. A soak also answers every
/// metric of [`METRICS`], over the whole soak.
const SOAK_METRICS: [SoakMetric; 11] = [
    ("rss_slope_mb_per_min", |s| Some(s.rss_slope_mb_per_min)),
    ("fds_slope_per_min", |s| Some(s.fds_slope_per_min)),
    ("threads_slope_per_min", |s| Some(s.threads_slope_per_min)),
    ("db_growth_bytes", |s| Some(s.db_growth_bytes as f64)),
    ("db_bytes_per_command", |s| s.db_bytes_per_command),
    ("db_bytes_per_uploaded_mb", |s| s.db_bytes_per_uploaded_mb),
    ("db_bytes_per_1k_ticks", |s| s.db_bytes_per_1k_ticks),
    ("db_quiet_bytes_per_1k_ticks", |s| {
        s.db_quiet_bytes_per_1k_ticks
    }),
    ("store_bytes_per_new_upload_byte", |s| {
        s.store_bytes_per_new_upload_byte
    }),
    ("server_subscribers_after", |s| {
        Some(s.server_subscribers_after)
    }),
    ("api_errors", |s| Some(s.api_errors as f64)),
];

/// Where a threshold's metric is read.
#[derive(Debug, Clone, Copy)]
enum Source {
    /// A run's summary (and a soak's, over the whole soak).
    Run(fn(&RunSummary) -> Option<f64>),
    /// A soak's summary only.
    Soak(fn(&SoakSummary) -> Option<f64>),
}

/// The `--threshold` help: the form and every metric of [`METRICS`] (a test keeps the two
/// lists equal).
pub const HELP: &str = "A pass/fail check on every run's summary: `METRIC OP NUMBER`, OP one of \
<, <=, >, >=, == (e.g. 'tick_p99_ms<16.7', 'frames_ratio>0.99'); repeatable. Any failed \
check makes the exit status 99. A metric the run could not measure (a CPU without the \
server's pid) fails. The metrics from rss_slope_mb_per_min on are a soak's (--soak); a soak \
answers the others over its whole length. The view_ and displayed_ metrics, \
nearest_at_60hz_share and within_1px_mean are a camera run's (--cameras, --view-budget). \
METRIC is one of: seconds, decoded_subscribers, idle_tick_p50_ms, \
idle_tick_p99_ms, idle_server_cpu_cores, tick_p50_ms, tick_p99_ms, latency_p50_ms, \
latency_p99_ms, latency_max_ms, frames_per_s, bytes_per_s, expected_frames_per_s, \
frames_ratio, skipped_ticks, resyncs, server_frames_dropped, server_resyncs, \
server_frames_built_per_s, server_frames_sent_per_s, errors, \
decoded_frames, server_cpu_cores, loadgen_cpu_cores, view_window_ratio_p99, \
view_window_ratio_max, view_window_ratio_p1, displayed_error_px_p99, displayed_error_px_max, \
nearest_at_60hz_share, within_1px_mean, rss_slope_mb_per_min, \
fds_slope_per_min, threads_slope_per_min, db_growth_bytes, db_bytes_per_command, \
db_bytes_per_uploaded_mb, db_bytes_per_1k_ticks, db_quiet_bytes_per_1k_ticks, \
store_bytes_per_new_upload_byte, \
server_subscribers_after, api_errors.";

/// A comparison of a threshold.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Op {
    /// `<`
    Lt,
    /// `<=`
    Le,
    /// `>`
    Gt,
    /// `>=`
    Ge,
    /// `==` (exact: meant for counters such as `errors==0`)
    Eq,
}

impl Op {
    /// The operators, longest first so that `<=` is not read as `<` and `=5`.
    const ALL: [(&'static str, Op); 5] = [
        ("<=", Op::Le),
        (">=", Op::Ge),
        ("==", Op::Eq),
        ("<", Op::Lt),
        (">", Op::Gt),
    ];

    /// The operator as written.
    fn text(self) -> &'static str {
        Op::ALL
            .iter()
            .find(|(_, op)| *op == self)
            .map_or("?", |(s, _)| s)
    }

    /// Whether `measured OP bound` holds.
    fn holds(self, measured: f64, bound: f64) -> bool {
        match self {
            Op::Lt => measured < bound,
            Op::Le => measured <= bound,
            Op::Gt => measured > bound,
            Op::Ge => measured >= bound,
            Op::Eq => measured == bound,
        }
    }
}

/// One `--threshold`: a metric of the summary, a comparison and a bound.
#[derive(Debug, Clone)]
pub struct Threshold {
    /// The metric's name, one of [`METRICS`].
    pub metric: &'static str,
    /// Where its value is read.
    value: Source,
    /// The comparison.
    pub op: Op,
    /// The number it is compared with.
    pub bound: f64,
    /// The expression as given, for the check table and the JSON.
    pub text: String,
}

impl Threshold {
    /// Parses `METRIC OP NUMBER` (spaces allowed around each part); the error names the
    /// expression and, for an unknown metric, the accepted ones.
    pub fn parse(text: &str) -> Result<Self, String> {
        let bad = |why: String| format!("bad threshold `{text}`: {why}");
        let at = text
            .find(['<', '>', '=', '!'])
            .ok_or_else(|| bad("expected METRIC OP NUMBER, OP one of <, <=, >, >=, ==".into()))?;
        let (name, rest) = (text[..at].trim(), &text[at..]);
        let (op_text, op) = Op::ALL
            .into_iter()
            .find(|(s, _)| rest.starts_with(s))
            .ok_or_else(|| bad("the operator must be one of <, <=, >, >=, ==".into()))?;
        let number = rest[op_text.len()..].trim();
        let bound: f64 = number
            .parse()
            .ok()
            .filter(|b: &f64| b.is_finite())
            .ok_or_else(|| bad(format!("`{number}` is not a finite number")))?;
        let run = METRICS
            .into_iter()
            .find(|(m, _)| *m == name)
            .map(|(m, f)| (m, Source::Run(f)));
        let soak = || {
            SOAK_METRICS
                .into_iter()
                .find(|(m, _)| *m == name)
                .map(|(m, f)| (m, Source::Soak(f)))
        };
        let (metric, value) = run
            .or_else(soak)
            .ok_or_else(|| bad(format!("unknown metric `{name}`; accepted: {}", names())))?;
        Ok(Self {
            metric,
            value,
            op,
            bound,
            text: text.trim().to_owned(),
        })
    }

    /// The metric's value in `run`, and whether the threshold holds (an unmeasured metric
    /// fails: a gate does not pass on a value it could not see).
    pub fn check(&self, run: &RunSummary) -> (Option<f64>, bool) {
        let measured = match self.value {
            Source::Run(f) => f(run),
            Source::Soak(_) => None,
        };
        self.judge(measured)
    }

    /// The metric's value in a soak, and whether the threshold holds (a run's metric is read
    /// from the soak's whole-length summary).
    pub fn check_soak(&self, soak: &SoakSummary) -> (Option<f64>, bool) {
        let measured = match self.value {
            Source::Run(f) => f(&soak.run),
            Source::Soak(f) => f(soak),
        };
        self.judge(measured)
    }

    /// A measured value (NaN: unmeasured) against the bound.
    fn judge(&self, measured: Option<f64>) -> (Option<f64>, bool) {
        let measured = measured.filter(|v| !v.is_nan());
        (
            measured,
            measured.is_some_and(|m| self.op.holds(m, self.bound)),
        )
    }
}

impl fmt::Display for Threshold {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.text)
    }
}

impl Serialize for Threshold {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&self.text)
    }
}

/// The accepted metric names, comma separated: a run's, then a soak's.
fn names() -> String {
    let run = METRICS.map(|(m, _)| m);
    let soak = SOAK_METRICS.map(|(m, _)| m);
    [run.as_slice(), soak.as_slice()].concat().join(", ")
}

/// One threshold checked against every run, as the JSON holds it.
#[derive(Debug, Clone, Serialize)]
pub struct Outcome {
    /// The expression as given.
    pub threshold: String,
    /// The metric it names.
    pub metric: &'static str,
    /// Its operator, as written.
    pub op: &'static str,
    /// The number the metric is compared with.
    pub bound: f64,
    /// Whether it held in every run.
    pub pass: bool,
    /// Its check in each run, in run order.
    pub runs: Vec<RunCheck>,
}

/// One threshold checked against one run.
#[derive(Debug, Clone, Serialize)]
pub struct RunCheck {
    /// The run's index in `runs` (0 first).
    pub run: usize,
    /// The run's scene size, to say which run of a sweep it was.
    pub characters: usize,
    /// The metric's value in the run (null when the run could not measure it).
    pub measured: Option<f64>,
    /// Whether the threshold held.
    pub pass: bool,
}

/// Every threshold against a soak (one row each, as run 1), in threshold order.
pub fn check_soak(thresholds: &[Threshold], soak: &SoakSummary) -> Vec<Outcome> {
    thresholds
        .iter()
        .map(|t| {
            let (measured, pass) = t.check_soak(soak);
            Outcome {
                threshold: t.text.clone(),
                metric: t.metric,
                op: t.op.text(),
                bound: t.bound,
                pass,
                runs: vec![RunCheck {
                    run: 0,
                    characters: soak.characters,
                    measured,
                    pass,
                }],
            }
        })
        .collect()
}

/// Every threshold against every run, in threshold order.
pub fn check_all(thresholds: &[Threshold], runs: &[RunSummary]) -> Vec<Outcome> {
    thresholds
        .iter()
        .map(|t| {
            let checks: Vec<RunCheck> = runs
                .iter()
                .enumerate()
                .map(|(i, r)| {
                    let (measured, pass) = t.check(r);
                    RunCheck {
                        run: i,
                        characters: r.characters,
                        measured,
                        pass,
                    }
                })
                .collect();
            Outcome {
                threshold: t.text.clone(),
                metric: t.metric,
                op: t.op.text(),
                bound: t.bound,
                pass: checks.iter().all(|c| c.pass),
                runs: checks,
            }
        })
        .collect()
}

/// The check table: a header, one row per threshold and run, and a closing line that names
/// the run of each failed check.
pub fn check_table(outcomes: &[Outcome]) -> String {
    let width = outcomes
        .iter()
        .map(|o| o.threshold.len())
        .max()
        .unwrap_or(0)
        .max("threshold".len());
    let mut text = format!(
        "{:<width$}  {:>3}  {:>10}  {:>12}  result\n",
        "threshold", "run", "characters", "measured"
    );
    let (mut total, mut failed) = (0, Vec::new());
    for o in outcomes {
        for c in &o.runs {
            text.push_str(&format!(
                "{:<width$}  {:>3}  {:>10}  {:>12}  {}\n",
                o.threshold,
                c.run + 1,
                c.characters,
                c.measured.map_or("n/a".into(), measured_text),
                if c.pass { "PASS" } else { "FAIL" }
            ));
            total += 1;
            if !c.pass {
                failed.push(format!(
                    "{} in run {} ({} characters)",
                    o.threshold,
                    c.run + 1,
                    c.characters
                ));
            }
        }
    }
    if failed.is_empty() {
        text.push_str(&format!("all {total} threshold checks passed"));
    } else {
        text.push_str(&format!(
            "{} of {total} threshold checks failed: {}",
            failed.len(),
            failed.join("; ")
        ));
    }
    text
}

/// A measured value: whole numbers as such (counters), the rest to three decimals.
fn measured_text(v: f64) -> String {
    if v.fract() == 0.0 && v.abs() < 1e15 {
        format!("{v:.0}")
    } else {
        format!("{v:.3}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::tests::summary;

    #[test]
    fn each_operator_parses_with_or_without_spaces() {
        for (text, op, bound) in [
            ("tick_p99_ms<16.7", Op::Lt, 16.7),
            ("tick_p99_ms <= 16.7", Op::Le, 16.7),
            (" frames_ratio>0.99 ", Op::Gt, 0.99),
            ("frames_ratio >=1", Op::Ge, 1.0),
            ("errors==0", Op::Eq, 0.0),
            ("latency_p99_ms<1e1", Op::Lt, 10.0),
            ("resyncs<=-0", Op::Le, 0.0),
        ] {
            let t = Threshold::parse(text).unwrap();
            assert_eq!((t.op, t.bound), (op, bound), "{text}");
            assert_eq!(t.text, text.trim());
        }
        assert_eq!(Threshold::parse("errors == 0").unwrap().metric, "errors");
    }

    #[test]
    fn a_bad_expression_is_refused_with_its_text_and_why() {
        for (text, why) in [
            ("tick_p99_ms", "expected METRIC OP NUMBER"),
            ("tick_p99_ms=16", "operator must be"),
            ("tick_p99_ms!=16", "operator must be"),
            ("tick_p99_ms=<16", "operator must be"),
            ("tick_p99_ms<", "`` is not a finite number"),
            ("tick_p99_ms<fast", "`fast` is not a finite number"),
            ("tick_p99_ms<NaN", "not a finite number"),
            ("tick_p99_ms<inf", "not a finite number"),
            ("tick_p99_ms<<1", "`<1` is not a finite number"),
            ("<16", "unknown metric ``"),
            (
                "tick_p99<16.7",
                "unknown metric `tick_p99`; accepted: seconds, ",
            ),
        ] {
            let e = Threshold::parse(text).unwrap_err();
            assert!(e.starts_with(&format!("bad threshold `{text}`: ")), "{e}");
            assert!(e.contains(why), "{text}: {e}");
        }
    }

    #[test]
    fn the_help_names_every_metric_in_order() {
        let listed = HELP.split("METRIC is one of: ").nth(1).unwrap();
        assert_eq!(listed, format!("{}.", names()));
    }

    #[test]
    fn every_metric_reads_its_summary_field() {
        let r = summary();
        let json = serde_json::to_value(&r).unwrap();
        for (name, value) in METRICS {
            let field = json[name].as_f64();
            assert_eq!(value(&r), field, "{name}");
        }
    }

    #[test]
    fn a_threshold_holds_by_its_operator_and_fails_on_an_unmeasured_value() {
        let r = summary();
        let check = |text: &str| Threshold::parse(text).unwrap().check(&r);
        assert_eq!(check("tick_p99_ms<16.7"), (Some(3.333), true));
        assert_eq!(check("tick_p99_ms<0"), (Some(3.333), false));
        assert_eq!(check("errors==0"), (Some(0.0), true));
        assert!(check("resyncs<=1").1);
        assert!(!check("resyncs<1").1);
        assert!(check("frames_ratio>=0.99").1);
        assert_eq!(check("server_cpu_cores<100"), (None, false));
    }

    #[test]
    fn the_check_table_names_the_failed_run_of_a_sweep() {
        let small = summary();
        let mut large = summary();
        large.characters = 10_000;
        large.tick_p99_ms = 98.25;
        let thresholds = [
            Threshold::parse("tick_p99_ms<16.7").unwrap(),
            Threshold::parse("errors==0").unwrap(),
        ];
        let outcomes = check_all(&thresholds, &[small, large]);
        assert_eq!(
            (outcomes[0].pass, outcomes[0].op, outcomes[1].pass),
            (false, "<", true)
        );
        assert_eq!(
            check_table(&outcomes),
            "threshold         run  characters      measured  result\n\
             tick_p99_ms<16.7    1        1000         3.333  PASS\n\
             tick_p99_ms<16.7    2       10000        98.250  FAIL\n\
             errors==0           1        1000             0  PASS\n\
             errors==0           2       10000             0  PASS\n\
             1 of 4 threshold checks failed: tick_p99_ms<16.7 in run 2 (10000 characters)"
        );
        let passing = check_all(&thresholds[1..], &[summary()]);
        assert!(check_table(&passing).ends_with("all 1 threshold checks passed"));
    }
}
