//! The command line: the flags, their checks, and the values a run derives from them.

use std::path::PathBuf;

use clap::Parser;
use rigstream_proto::v1 as pb;
use serde::Serialize;

use crate::BoxError;
use crate::threshold::{self, Threshold};

/// The exit statuses, as `--help` ends.
const EXIT_STATUS: &str = "Exit status: 0 every run completed and every --threshold held; \
1 a run failed; 64 bad flags or a bad --threshold (nothing was run); 70 no runtime started; \
99 every run completed and a --threshold failed (the check table says which, in which run).";

/// Load-test a rigstream server.
#[derive(Debug, Parser, Clone, Serialize)]
#[command(name = "rigstream-loadgen", version, about, after_help = EXIT_STATUS)]
pub struct Args {
    /// Start this `rigstream` binary (`serve`, ports 0, a temporary data dir) and test it.
    #[arg(long)]
    pub serve: Option<PathBuf>,
    /// HTTP address of a running server (with --grpc and --token instead of --serve).
    #[arg(long)]
    pub http: Option<String>,
    /// gRPC address of a running server.
    #[arg(long)]
    pub grpc: Option<String>,
    /// A control-scope token of a running server.
    #[arg(long)]
    #[serde(serialize_with = "redacted")]
    pub token: Option<String>,
    /// The running server's process id (for its CPU use).
    #[arg(long)]
    pub server_pid: Option<u32>,
    /// Characters in the scene (a seeded Fox crowd).
    #[arg(long, default_value_t = 1000)]
    pub characters: usize,
    /// Run once per character count (comma separated) instead of --characters.
    #[arg(long, value_delimiter = ',')]
    pub sweep: Vec<usize>,
    /// A scenario file to load instead of the crowd (asset names as the server stores them).
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Subscribers.
    #[arg(long, default_value_t = 100)]
    pub subscribers: usize,
    /// Characters per subscriber (its interest set; 0: all).
    #[arg(long, default_value_t = 100)]
    pub interest: usize,
    /// How interest sets are drawn: `consecutive` (subscriber i watches ids i·K … i·K+K−1,
    /// wrapping: with K·subscribers a multiple of the crowd, only n/K distinct sets),
    /// `random` (K ids drawn per subscriber, seeded: sets overlap but rarely repeat) or
    /// `sphere` (a sphere around a seeded point of the crowd's square holding K characters on
    /// average, as a camera's view would; members change as characters walk).
    #[arg(long, value_enum, default_value_t = InterestKind::Consecutive)]
    pub interest_kind: InterestKind,
    /// `ws` or `grpc`.
    #[arg(long, default_value = "ws")]
    pub transport: String,
    /// Rate divisor (1, 2, 3, 4, 6).
    #[arg(long, default_value_t = 1)]
    pub rate: u32,
    /// `preview`, `exact`, `crowd` or `raw`.
    #[arg(long, default_value = "preview")]
    pub profile: String,
    /// Seconds of the measured phase (and of the idle baseline before it).
    #[arg(long, default_value_t = 10.0)]
    pub seconds: f64,
    /// Seconds to let the scene (and then the subscribers) settle before measuring.
    #[arg(long, default_value_t = 2.0)]
    pub warmup: f64,
    /// Fraction of subscribers fully decoded (at least one).
    #[arg(long, default_value_t = 0.05)]
    pub decode_fraction: f64,
    /// Give every subscriber a camera in the crowd (eye height, seeded heading, 1920 × 1080,
    /// 60°) and measure what its decoding subscribers display: the displayed error in pixels,
    /// whether the nearest on-screen characters arrive at 60 Hz, how many are shown within
    /// 1 px. The crowd's Foxes get their real size (scale 0.01), and the crowd is replayed
    /// here afterwards from the working directory's `assets/` for the exact poses. With
    /// `--interest-kind sphere` the sphere is centred on the camera (the fixed-options
    /// baseline of `--view-budget`).
    #[arg(long)]
    pub cameras: bool,
    /// Send each subscriber's camera as its view with this budget, bytes per second
    /// (16,000 to 125,000,000): the server chooses tiers per viewer. Implies --cameras, and
    /// every subscriber's interest is the whole scene.
    #[arg(long, value_name = "BYTES_PER_S")]
    pub view_budget: Option<u32>,
    /// --cameras: displayed ticks measured per decoding subscriber.
    #[arg(long, default_value_t = 60)]
    pub error_ticks: u64,
    /// Write the summary here (JSON).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Write a plot here (SVG): latency over time, or the sweep's curves.
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// A soak instead of a run: the scene for --seconds with churn (subscribers leaving and
    /// joining, characters spawned and despawned, commands, uploads), the server's RSS, fds,
    /// threads and database sampled, their slopes over the last third checked.
    #[arg(long)]
    pub soak: bool,
    /// Soak: seconds between churn rounds.
    #[arg(long, default_value_t = 10.0)]
    pub churn_every: f64,
    /// Soak: the share of subscribers replaced each churn round.
    #[arg(long, default_value_t = 0.1)]
    pub subscriber_churn: f64,
    /// Soak: the share of characters despawned and as many spawned each busy churn round.
    #[arg(long, default_value_t = 0.02)]
    pub character_churn: f64,
    /// Soak: the share of churn rounds that are quiet (nothing journaled or uploaded), in
    /// which the database's growth with ticks and subscribers alone is measured.
    #[arg(long, default_value_t = 0.25)]
    pub quiet_share: f64,
    /// Soak: controller commands per second in busy rounds (one command a call).
    #[arg(long, default_value_t = 10.0)]
    pub commands_per_s: f64,
    /// Soak: seconds between uploads in busy rounds (a new small BVH, and every other time
    /// `assets/Fox.glb` again).
    #[arg(long, default_value_t = 30.0)]
    pub upload_every: f64,
    /// Soak: seconds between samples of the server's RSS, fds, threads and database.
    #[arg(long, default_value_t = 5.0)]
    pub sample_every: f64,
    /// Soak: the slopes are fitted over the last this many seconds (default a third of
    /// --seconds).
    #[arg(long)]
    pub slope_last: Option<f64>,
    /// Soak: the seed of the churn schedule.
    #[arg(long, default_value_t = 26)]
    pub seed: u64,
    /// Soak: the running server's data dir (its `rigstream.db`); --serve knows its own.
    #[arg(long)]
    pub data_dir: Option<PathBuf>,
    /// A pass/fail check on every run's summary, `METRIC OP NUMBER` (see --help).
    #[arg(long, value_name = "EXPR", value_parser = Threshold::parse, long_help = threshold::HELP)]
    pub threshold: Vec<Threshold>,
}

/// A secret flag in the JSON: `"redacted"` when given, null when not, so a file that CI keeps
/// says a token was used without holding it.
fn redacted<S: serde::Serializer>(value: &Option<String>, s: S) -> Result<S::Ok, S::Error> {
    match value {
        Some(_) => s.serialize_str("redacted"),
        None => s.serialize_none(),
    }
}

/// How interest sets are drawn (`--interest-kind`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum InterestKind {
    /// Consecutive ids from subscriber i · K, wrapping.
    Consecutive,
    /// K ids drawn per subscriber from a seeded generator.
    Random,
    /// A sphere holding K characters on average.
    Sphere,
}

/// How subscribers reach the server.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Transport {
    /// `ws://<http>/v1/scenes/<id>/stream`, binary `ServerMessage`s.
    Ws,
    /// `StreamService.Subscribe` over the gRPC listener.
    Grpc,
}

impl Args {
    /// The transport, and the measured phase bounded: a load run always ends by itself.
    pub fn check(&self) -> Result<Transport, BoxError> {
        let transport = match self.transport.as_str() {
            "ws" => Transport::Ws,
            "grpc" => Transport::Grpc,
            _ => return Err("--transport must be ws or grpc".into()),
        };
        if !(self.seconds > 0.0 && self.seconds <= 3600.0) {
            return Err("--seconds must be in (0, 3600]: load runs are bounded".into());
        }
        if self.soak {
            self.check_soak()?;
        }
        self.check_cameras()?;
        Ok(transport)
    }

    /// The soak's flags: positive periods, shares in [0, 1], a slope window inside the run.
    fn check_soak(&self) -> Result<(), BoxError> {
        if !self.sweep.is_empty() || self.scenario.is_some() {
            return Err("--soak runs one crowd: leave out --sweep and --scenario".into());
        }
        let positive = [
            (self.churn_every, "--churn-every"),
            (self.upload_every, "--upload-every"),
            (self.sample_every, "--sample-every"),
        ];
        for (v, flag) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{flag} must be a positive number of seconds").into());
            }
        }
        for (v, flag) in [
            (self.subscriber_churn, "--subscriber-churn"),
            (self.character_churn, "--character-churn"),
            (self.quiet_share, "--quiet-share"),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return Err(format!("{flag} must be a share in [0, 1]").into());
            }
        }
        if !(self.commands_per_s.is_finite() && self.commands_per_s >= 0.0) {
            return Err("--commands-per-s must be 0 or more".into());
        }
        let window = self.slope_window();
        if !(window >= 2.0 * self.sample_every && window <= self.seconds) {
            return Err("--slope-last must hold at least two samples and fit in --seconds".into());
        }
        Ok(())
    }

    /// The camera flags: a budget the server takes, the crowd (which is replayed), a bounded
    /// measured span.
    fn check_cameras(&self) -> Result<(), BoxError> {
        if let Some(b) = self.view_budget
            && !(16_000..=125_000_000).contains(&b)
        {
            return Err(format!(
                "--view-budget {b}: send bytes per second from 16000 to 125000000"
            )
            .into());
        }
        if self.with_cameras() && (self.scenario.is_some() || self.soak) {
            return Err(
                "--cameras and --view-budget run the crowd (it is replayed for the exact poses): \
                 leave out --scenario and --soak"
                    .into(),
            );
        }
        if !(1..=600).contains(&self.error_ticks) {
            return Err("--error-ticks must be 1 to 600".into());
        }
        Ok(())
    }

    /// Whether subscribers have cameras (`--cameras` or `--view-budget`).
    pub fn with_cameras(&self) -> bool {
        self.cameras || self.view_budget.is_some()
    }

    /// Seconds at the end of a soak its slopes are fitted over.
    pub fn slope_window(&self) -> f64 {
        self.slope_last.unwrap_or(self.seconds / 3.0)
    }

    /// The scene sizes to run: the sweep's, or `--characters` alone.
    pub fn sizes(&self) -> Vec<usize> {
        if self.sweep.is_empty() {
            vec![self.characters]
        } else {
            self.sweep.clone()
        }
    }

    /// The largest scene of this invocation (at least one character), for the server's quota.
    pub fn max_characters(&self) -> usize {
        self.sweep
            .iter()
            .copied()
            .max()
            .unwrap_or(self.characters)
            .max(1)
    }

    /// The stream profile subscribers ask for (an unknown name asks for `preview`).
    pub fn profile(&self) -> i32 {
        let profile = match self.profile.as_str() {
            "exact" => pb::Profile::Exact,
            "raw" => pb::Profile::Raw,
            "crowd" => pb::Profile::Crowd,
            _ => pb::Profile::Preview,
        };
        profile as i32
    }

    /// Every how many subscribers one is fully decoded: the rounded inverse of
    /// `--decode-fraction`, so subscriber 0 always is.
    pub fn decode_every(&self) -> usize {
        (1.0 / self.decode_fraction.clamp(1e-6, 1.0))
            .round()
            .max(1.0) as usize
    }
}
