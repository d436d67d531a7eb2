//! The soak (`--soak`): one crowd of N characters and M subscribers for `--seconds`, with churn
//! on a seeded schedule, sampled every few seconds, and judged by whether the server reaches a
//! plateau.
//!
//! Every `--churn-every` seconds a round replaces `--subscriber-churn` of the subscribers
//! (they close and as many new ones open, on interest sets drawn from the characters alive
//! then) and draws, from the seed, whether the round is *busy* or *quiet* (`--quiet-share` of them). A
//! busy round also despawns `--character-churn` of the characters and spawns as many (Foxes,
//! every fourth a morph cube), sends `--commands-per-s` controller commands (play, crossfade,
//! speed, morph weight; one a call, so one journal row each) and an upload every
//! `--upload-every` seconds (a new small BVH, and every other time `assets/Fox.glb` again,
//! whose content the store already holds). A quiet round journals nothing, so the database's
//! growth can be told apart from the ticks'.
//!
//! Each sample reads the server's `/metrics` (RSS, open fds, threads, subscribers, ticks) and
//! its data dir (the database's bytes on disk and in use, the asset store) beside this tool's
//! counts (journaled commands, uploaded bytes). At the end: the least-squares slope per minute
//! of RSS, fds and threads over the last `--slope-last` seconds, and the database's growth
//! fitted to what was journaled, uploaded and ticked (bytes per command, per uploaded MB and
//! per thousand ticks), as a check table under `--threshold`.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant, SystemTime};

use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use rigstream_proto::v1 as pb;
use serde::Serialize;
use serde_json::json;
use tokio::task::JoinHandle;

use crate::BoxError;
use crate::cli::{Args, Transport};
use crate::db_size::{self, DbSize};
use crate::fit::{Row, least_squares, slope};
use crate::metrics_scrape::{Scrape, Window};
use crate::plot::{Panel, plot_panels};
use crate::report::{RunSummary, SOAK_FORMAT, SoakDocument, rfc3339_utc, write_soak_json};
use crate::run::{crowd, summarise};
use crate::subscriber::{Shared, SubStats, subscriber};
use crate::sweep::Verdict;
use crate::target::Target;
use crate::threshold::{check_soak, check_table};

/// Seconds the server is given after the last subscriber left, before the final sample.
const SETTLE_S: f64 = 2.0;

/// The tick the schedule waits for: past the scene's first state snapshot (every 600 ticks by
/// default), a row written once whose pages would otherwise count as growth.
const FIRST_STATE_SNAPSHOT_TICK: u64 = 660;

/// The Fox's clips the commands name.
const CLIPS: [&str; 3] = ["Survey", "Walk", "Run"];

/// Runs the soak of `args` and reports it: the check table printed, the JSON and the plot
/// written when asked for.
pub async fn soak(args: Args) -> Result<Verdict, BoxError> {
    let started_at = rfc3339_utc(SystemTime::now());
    let transport = args.check()?;
    let target = Target::from_args(&args).await?;
    // The scene, its assets, the idle baseline and the first subscribers.
    let mut s = Soak::setup(&target, &args, transport).await?;
    // The churn schedule to its end, sampled as it goes.
    s.run_schedule().await?;
    // Every subscriber closed, the server given a moment, the last sample.
    let summary = s.wind_down().await?;
    target.delete_scene(&s.scene).await;
    // The figures, the thresholds, the files.
    print_soak(&summary);
    let outcomes = check_soak(&args.threshold, &summary);
    if !outcomes.is_empty() {
        println!("{}", check_table(&outcomes));
    }
    let passed = outcomes.iter().all(|o| o.pass);
    if let Some(p) = &args.out {
        let doc = SoakDocument {
            format: SOAK_FORMAT,
            loadgen_version: env!("CARGO_PKG_VERSION"),
            server_version: target.version.as_deref(),
            started_at: &started_at,
            config: &args,
            passed,
            thresholds: &outcomes,
            soak: &summary,
        };
        write_soak_json(p, &doc)?;
    }
    if let Some(p) = &args.plot {
        plot_soak(p, &summary)?;
    }
    Ok(if passed {
        Verdict::Passed
    } else {
        Verdict::ThresholdFailed
    })
}

/// One sample of the server and of this tool's counts.
#[derive(Debug, Clone, Serialize)]
pub struct Sample {
    /// Seconds since the churn schedule started.
    pub t_s: f64,
    /// The server's resident memory (`process_resident_memory_bytes`).
    pub rss_bytes: f64,
    /// The server's open file descriptors.
    pub open_fds: f64,
    /// The server's threads.
    pub threads: f64,
    /// Subscribers the server counts (`rigstream_subscribers`, every transport).
    pub server_subscribers: f64,
    /// Characters the server counts.
    pub server_characters: f64,
    /// Ticks the server ran so far (its tick histogram's count).
    pub ticks: f64,
    /// `rigstream.db` and its `-wal` on disk.
    pub db_file_bytes: u64,
    /// The database's pages in use × page size.
    pub db_used_bytes: u64,
    /// The asset store (`<data_dir>/assets`) on disk.
    pub store_bytes: u64,
    /// Calls journaled so far (commands, spawns, despawns acknowledged).
    pub journaled: u64,
    /// Bytes uploaded so far.
    pub uploaded_bytes: u64,
    /// Of those, bytes of content the store did not hold yet.
    pub new_upload_bytes: u64,
    /// Subscribers of this tool open at the sample.
    pub subscribers: usize,
    /// The churn round the sample fell in (0 before the first).
    pub round: u64,
    /// Whether that round was quiet (nothing journaled or uploaded).
    pub quiet: bool,
}

/// What a soak found. Fields are written in this order; tools read them by name.
#[derive(Debug, Clone, Serialize)]
pub struct SoakSummary {
    /// Wall seconds of the churn schedule.
    pub seconds: f64,
    /// The seconds at the end the slopes are fitted over.
    pub slope_window_s: f64,
    /// Characters at the start (the crowd).
    pub characters: usize,
    /// Subscribers kept open.
    pub subscribers: usize,
    /// Churn rounds, and how many of them were busy.
    pub churn_rounds: u64,
    /// Busy rounds (journaled traffic).
    pub busy_rounds: u64,
    /// Subscribers opened over the soak (the first M included).
    pub subscribers_joined: u64,
    /// Subscribers closed: by churn, and the rest at the end.
    pub subscribers_left: u64,
    /// Characters spawned.
    pub spawned: u64,
    /// Characters despawned.
    pub despawned: u64,
    /// Controller commands acknowledged.
    pub commands: u64,
    /// Journal rows written for this tool's calls: commands, spawns and despawns.
    pub journaled: u64,
    /// Uploads answered 200.
    pub uploads: u64,
    /// Of those, uploads of content the store did not hold.
    pub new_uploads: u64,
    /// Bytes uploaded.
    pub uploaded_bytes: u64,
    /// Bytes of new content uploaded.
    pub new_upload_bytes: u64,
    /// JSON API calls that were not answered 200.
    pub api_errors: u64,
    /// The first of them.
    pub first_api_error: Option<String>,
    /// RSS, MB (10^6 bytes): first sample, the slope window's first, the last.
    pub rss_mb: [f64; 3],
    /// Open fds: first sample, the slope window's first, the last.
    pub open_fds: [f64; 3],
    /// Threads: first sample, the slope window's first, the last.
    pub threads: [f64; 3],
    /// Least-squares slope of RSS over the slope window, MB per minute.
    pub rss_slope_mb_per_min: f64,
    /// Least-squares slope of the open fds over the slope window, per minute.
    pub fds_slope_per_min: f64,
    /// Least-squares slope of the threads over the slope window, per minute.
    pub threads_slope_per_min: f64,
    /// Growth of the database's pages in use over the soak.
    pub db_growth_bytes: i64,
    /// Growth of `rigstream.db` plus `-wal` on disk over the soak.
    pub db_file_growth_bytes: i64,
    /// Growth of the asset store over the soak.
    pub store_growth_bytes: i64,
    /// The database's bytes in use fitted (least squares over every sample) as a constant
    /// plus bytes per journaled command, per uploaded byte of new content and per tick: the
    /// first coefficient (null when the soak cannot tell them apart).
    pub db_bytes_per_command: Option<f64>,
    /// The same fit's bytes per uploaded MB (10^6 bytes) of new content.
    pub db_bytes_per_uploaded_mb: Option<f64>,
    /// The same fit's bytes per thousand ticks: what grows with time alone.
    pub db_bytes_per_1k_ticks: Option<f64>,
    /// The database's growth in quiet rounds (between samples of one quiet round, when
    /// nothing is journaled or uploaded but subscribers still churn) per thousand ticks run
    /// in them: what grows with ticks and subscribers, measured apart from the journal.
    pub db_quiet_bytes_per_1k_ticks: Option<f64>,
    /// Ticks between samples of one quiet round, over which that is measured.
    pub quiet_ticks: f64,
    /// The asset store's growth over the new content uploaded (1: stored once, as is).
    pub store_bytes_per_new_upload_byte: Option<f64>,
    /// Subscribers the server still counted `SETTLE_S` after every one of this tool's closed.
    pub server_subscribers_after: f64,
    /// Ticks the server ran over the soak.
    pub ticks: f64,
    /// The server load of the whole soak, as a run's summary (subscribers counted over their
    /// open time; the idle baseline is the crowd before any subscriber).
    pub run: RunSummary,
    /// Every sample, in order.
    pub samples: Vec<Sample>,
}

/// A subscriber of the soak and when it opened.
struct Open {
    /// Its own stop flag (and the soak's clock).
    shared: Arc<Shared>,
    /// Its task.
    task: JoinHandle<SubStats>,
    /// When it opened.
    since: Instant,
}

/// The soak's shared state: the scene, the schedule's generator and every count.
struct Soak<'a> {
    t: &'a Target,
    args: &'a Args,
    transport: Transport,
    /// Where the database and asset store are.
    data_dir: PathBuf,
    scene: String,
    /// The Fox's content hash (spawned characters).
    fox: String,
    /// The morph cube's content hash, when the server has it.
    cube: Option<String>,
    /// `assets/Fox.glb`'s bytes, re-uploaded.
    fox_bytes: Option<Vec<u8>>,
    /// Characters alive, and which of them are cubes.
    live: Vec<u64>,
    cubes: BTreeSet<u64>,
    rng: StdRng,
    /// The soak's clock: the schedule's zero.
    start: Instant,
    open: Vec<Open>,
    closing: Vec<JoinHandle<SubStats>>,
    all: SubStats,
    /// Seconds of subscriber time (every subscriber's open time) so far.
    subscriber_s: f64,
    joined: u64,
    left: u64,
    rounds: u64,
    busy_rounds: u64,
    busy: bool,
    spawned: u64,
    despawned: u64,
    commands: u64,
    uploads: u64,
    new_uploads: u64,
    uploaded_bytes: u64,
    new_upload_bytes: u64,
    api_errors: u64,
    first_api_error: Option<String>,
    samples: Vec<Sample>,
    idle: Window,
    first: Option<Scrape>,
}

impl<'a> Soak<'a> {
    /// The crowd, the assets it spawns, its idle baseline, and the first M subscribers.
    async fn setup(
        t: &'a Target,
        args: &'a Args,
        transport: Transport,
    ) -> Result<Soak<'a>, BoxError> {
        let data_dir = t
            .data_dir
            .clone()
            .ok_or("--soak reads the server's database: give --serve BIN, or --data-dir DIR")?;
        let scene = t.create_scene(&crowd(args.characters, 1.0)).await?;
        let n = t.scene_characters(&scene).await?;
        let fox_bytes = std::fs::read(Path::new("assets").join("Fox.glb")).ok();
        let (fox, cube) = asset_hashes(t).await?;
        past_first_state_snapshot(t, &scene).await?;
        let before = Scrape::take(t).await?;
        tokio::time::sleep(Duration::from_secs_f64(args.warmup)).await;
        let idle = Window {
            before,
            after: Scrape::take(t).await?,
            scene: scene.clone(),
        };
        let mut s = Soak {
            t,
            args,
            transport,
            data_dir,
            scene,
            fox,
            cube,
            fox_bytes,
            live: (0..n as u64).collect(),
            cubes: BTreeSet::new(),
            rng: StdRng::seed_from_u64(args.seed),
            start: Instant::now(),
            open: Vec::new(),
            closing: Vec::new(),
            all: SubStats::default(),
            subscriber_s: 0.0,
            joined: 0,
            left: 0,
            rounds: 0,
            busy_rounds: 0,
            busy: true,
            spawned: 0,
            despawned: 0,
            commands: 0,
            uploads: 0,
            new_uploads: 0,
            uploaded_bytes: 0,
            new_upload_bytes: 0,
            api_errors: 0,
            first_api_error: None,
            samples: Vec::new(),
            idle,
            first: None,
        };
        for _ in 0..args.subscribers {
            s.join_one();
        }
        tokio::time::sleep(Duration::from_secs_f64(args.warmup)).await;
        s.start = Instant::now();
        s.first = Some(s.sample().await?);
        Ok(s)
    }

    /// The schedule: churn rounds, commands, uploads and samples, each at its next time, in
    /// time order, until `--seconds`.
    async fn run_schedule(&mut self) -> Result<(), BoxError> {
        let a = self.args;
        let command_every = if a.commands_per_s > 0.0 {
            1.0 / a.commands_per_s
        } else {
            f64::INFINITY
        };
        let (mut churn, mut command, mut upload, mut sample) =
            (a.churn_every, 0.0, a.upload_every / 2.0, a.sample_every);
        loop {
            let next = churn.min(command).min(upload).min(sample);
            if next >= a.seconds {
                break;
            }
            tokio::time::sleep_until((self.start + Duration::from_secs_f64(next)).into()).await;
            if next == sample {
                let _ = self.sample().await?;
                sample += a.sample_every;
            } else if next == churn {
                self.churn_round().await;
                churn += a.churn_every;
            } else if next == command {
                if self.busy {
                    self.command().await;
                }
                command += command_every;
            } else {
                if self.busy {
                    self.upload().await;
                }
                upload += a.upload_every;
            }
        }
        tokio::time::sleep_until((self.start + Duration::from_secs_f64(a.seconds)).into()).await;
        Ok(())
    }

    /// A churn round: subscribers replaced, then whether the next round is busy, and a busy
    /// one's characters replaced.
    async fn churn_round(&mut self) {
        self.rounds += 1;
        let k = share(self.args.subscribers, self.args.subscriber_churn);
        for _ in 0..k.min(self.open.len()) {
            let at = self.rng.random_range(0..self.open.len());
            self.leave(at);
        }
        for _ in 0..k {
            self.join_one();
        }
        self.busy = self.rng.random::<f64>() >= self.args.quiet_share;
        if self.busy {
            self.busy_rounds += 1;
            self.character_churn().await;
        }
    }

    /// Despawns a share of the live characters and spawns as many.
    async fn character_churn(&mut self) {
        let k = share(self.args.characters, self.args.character_churn);
        for _ in 0..k.min(self.live.len().saturating_sub(1)) {
            let id = self
                .live
                .swap_remove(self.rng.random_range(0..self.live.len()));
            self.cubes.remove(&id);
            let path = format!("/v1/scenes/{}/characters/{id}", self.scene);
            if self
                .api(self.t.delete_json(&path).await, "despawn")
                .is_some()
            {
                self.despawned += 1;
            }
        }
        for _ in 0..k {
            self.spawn().await;
        }
    }

    /// Spawns a Fox walking at a random point of the crowd's square, every fourth spawn a
    /// morph cube (when the server has it).
    async fn spawn(&mut self) {
        let side = ((self.args.characters as f64).sqrt() * 2.0).max(4.0);
        let (x, z) = (
            (self.rng.random::<f64>() - 0.5) * side,
            (self.rng.random::<f64>() - 0.5) * side,
        );
        let cube = self.cube.clone().filter(|_| self.spawned % 4 == 3);
        let body = json!({
            "assetHash": cube.as_deref().unwrap_or(&self.fox),
            "clip": if cube.is_some() { "" } else { "Walk" },
            "world": { "translation": { "x": x, "y": 0.0, "z": z } },
        });
        let path = format!("/v1/scenes/{}/characters", self.scene);
        let answer = self.t.post_json(&path, &body).await;
        let Some(v) = self.api(answer, "spawn") else {
            return;
        };
        let id = &v["characterId"];
        if let Some(id) = id.as_str().and_then(|s| s.parse().ok()).or(id.as_u64()) {
            self.spawned += 1;
            self.live.push(id);
            if cube.is_some() {
                self.cubes.insert(id);
            }
        }
    }

    /// One controller command to a random live character: play, crossfade or speed for a
    /// Fox, a morph weight for a cube.
    async fn command(&mut self) {
        if self.live.is_empty() {
            return;
        }
        let id = self.live[self.rng.random_range(0..self.live.len())];
        let clip = CLIPS[self.rng.random_range(0..CLIPS.len())];
        let op = if self.cubes.contains(&id) {
            json!({ "morphWeight": { "target": "0", "weight": self.rng.random::<f64>(), "rampS": 0.25 } })
        } else {
            match self.rng.random_range(0..3) {
                0 => json!({ "play": { "clip": clip, "fadeInS": 0.2 } }),
                1 => json!({ "crossfade": { "clip": clip, "durationS": 0.5 } }),
                _ => json!({ "speed": 0.5 + self.rng.random::<f64>() }),
            }
        };
        let mut command = json!({ "characterId": id.to_string() });
        if let (Some(c), Some(o)) = (command.as_object_mut(), op.as_object()) {
            c.extend(o.clone());
        }
        let path = format!("/v1/scenes/{}/commands", self.scene);
        let answer = self
            .t
            .post_json(&path, &json!({ "commands": [command] }))
            .await;
        if self.api(answer, "commands").is_some() {
            self.commands += 1;
        }
    }

    /// An upload: `assets/Fox.glb` again every other time (when it is there), otherwise a
    /// new small BVH whose content no upload had.
    async fn upload(&mut self) {
        let again = self.uploads % 2 == 1;
        let (name, bytes, new) = match (&self.fox_bytes, again) {
            (Some(fox), true) => ("Fox.glb".to_owned(), fox.clone(), false),
            _ => {
                let n = self.new_uploads;
                (format!("soak-{n}.bvh"), small_bvh(n, &mut self.rng), true)
            }
        };
        let size = bytes.len() as u64;
        let answer = self.t.upload(&name, bytes).await;
        if self.api(answer, "upload").is_some() {
            self.uploads += 1;
            self.uploaded_bytes += size;
            if new {
                self.new_uploads += 1;
                self.new_upload_bytes += size;
            }
        }
    }

    /// Opens one subscriber on an interest set drawn from the live characters.
    fn join_one(&mut self) {
        let i = self.joined as usize;
        let mut ids = Vec::new();
        let k = self.args.interest;
        if k > 0 && k < self.live.len() {
            ids = rand::seq::index::sample(&mut self.rng, self.live.len(), k)
                .into_iter()
                .map(|at| self.live[at])
                .collect();
            ids.sort_unstable();
        }
        let shared = Arc::new(Shared {
            http: self.t.http.clone(),
            grpc: self.t.grpc.clone(),
            token: self.t.token.clone(),
            transport: self.transport,
            measuring: AtomicBool::new(true),
            stop: AtomicBool::new(false),
            start: self.start,
            per_viewer_seconds: false,
            error_ticks: 0,
        });
        let req = pb::SubscribeRequest {
            scene_id: self.scene.clone(),
            rate_divisor: self.args.rate,
            profile: self.args.profile(),
            character_ids: ids,
            ..Default::default()
        };
        let decode = i.is_multiple_of(self.args.decode_every());
        let task = tokio::spawn(subscriber(shared.clone(), req, decode, None));
        self.open.push(Open {
            shared,
            task,
            since: Instant::now(),
        });
        self.joined += 1;
    }

    /// Closes the open subscriber at `at` (its counters are merged once it has ended).
    fn leave(&mut self, at: usize) {
        let o = self.open.swap_remove(at);
        o.shared.stop.store(true, Ordering::Relaxed);
        self.subscriber_s += o.since.elapsed().as_secs_f64();
        self.closing.push(o.task);
        self.left += 1;
    }

    /// Merges the counters of closed subscribers that have ended.
    async fn reap(&mut self) -> Result<(), BoxError> {
        let mut waiting = Vec::new();
        for task in std::mem::take(&mut self.closing) {
            if task.is_finished() {
                self.all.merge(task.await?);
            } else {
                waiting.push(task);
            }
        }
        self.closing = waiting;
        Ok(())
    }

    /// One sample: the server's metrics and data dir beside this tool's counts; the reading
    /// is returned for the run's window.
    async fn sample(&mut self) -> Result<Scrape, BoxError> {
        self.reap().await?;
        let m = Scrape::take(self.t).await?;
        let db: DbSize = db_size::read(&self.data_dir);
        self.samples.push(Sample {
            t_s: self.start.elapsed().as_secs_f64(),
            rss_bytes: m.value("process_resident_memory_bytes"),
            open_fds: m.value("process_open_fds"),
            threads: m.value("process_threads"),
            server_subscribers: m.value("rigstream_subscribers"),
            server_characters: m.value("rigstream_characters"),
            ticks: m.value("rigstream_tick_duration_seconds_count"),
            db_file_bytes: db.file_bytes,
            db_used_bytes: db.used_bytes,
            store_bytes: db_size::dir_bytes(&self.data_dir.join("assets")),
            journaled: self.commands + self.spawned + self.despawned,
            uploaded_bytes: self.uploaded_bytes,
            new_upload_bytes: self.new_upload_bytes,
            subscribers: self.open.len(),
            round: self.rounds,
            quiet: !self.busy,
        });
        Ok(m)
    }

    /// A JSON API answer: its JSON when 200, else counted as an error (the first kept).
    fn api(
        &mut self,
        answer: Result<(u16, serde_json::Value), BoxError>,
        what: &str,
    ) -> Option<serde_json::Value> {
        let why = match answer {
            Ok((200, v)) => return Some(v),
            Ok((status, v)) => format!("{what}: {status} {v}"),
            Err(e) => format!("{what}: {e}"),
        };
        self.api_errors += 1;
        self.first_api_error.get_or_insert(why);
        None
    }

    /// Every subscriber closed and merged, the server given `SETTLE_S`, the last sample, and
    /// the summary of it all.
    async fn wind_down(&mut self) -> Result<SoakSummary, BoxError> {
        let end = Scrape::take(self.t).await?;
        let seconds = self.start.elapsed().as_secs_f64();
        while !self.open.is_empty() {
            self.leave(self.open.len() - 1);
        }
        for task in std::mem::take(&mut self.closing) {
            self.all.merge(task.await?);
        }
        tokio::time::sleep(Duration::from_secs_f64(SETTLE_S)).await;
        let _ = self.sample().await?;
        let first = self.first.take().ok_or("no first sample")?;
        let measured = Window {
            before: first,
            after: end,
            scene: self.scene.clone(),
        };
        Ok(self.summarise(seconds, &measured))
    }

    /// The figures of the soak from its samples and counts.
    fn summarise(&self, seconds: f64, measured: &Window) -> SoakSummary {
        let a = self.args;
        let s = &self.samples;
        let (first, last) = (&s[0], &s[s.len() - 1]);
        // The final sample follows the subscribers' close: the slopes end at the one before.
        let loaded = &s[..s.len() - 1];
        let from = seconds - a.slope_window();
        let window: Vec<&Sample> = loaded.iter().filter(|x| x.t_s >= from).collect();
        let fit = |f: fn(&Sample) -> f64| {
            let points: Vec<(f64, f64)> = window.iter().map(|x| (x.t_s / 60.0, f(x))).collect();
            slope(&points)
        };
        let at3 = |f: fn(&Sample) -> f64| {
            [
                f(first),
                window.first().map_or(f64::NAN, |x| f(x)),
                loaded.last().map_or(f64::NAN, f),
            ]
        };
        let rss_mb = |x: &Sample| x.rss_bytes / 1e6;
        let db = db_fit(loaded);
        let (quiet_bytes, quiet_ticks) = quiet_growth(loaded);
        let mut run = summarise(a, self.live.len(), &self.idle, measured, &self.all, 0);
        // Subscribers came and went: the frames expected are their open seconds at the rate.
        let expected = self.subscriber_s * 60.0 / f64::from(a.rate.max(1)) / run.seconds;
        run.expected_frames_per_s = expected;
        run.frames_ratio = if expected > 0.0 {
            run.frames_per_s / expected
        } else {
            1.0
        };
        let growth = |f: fn(&Sample) -> u64| f(last) as i64 - f(first) as i64;
        SoakSummary {
            seconds,
            slope_window_s: a.slope_window(),
            characters: a.characters,
            subscribers: a.subscribers,
            churn_rounds: self.rounds,
            busy_rounds: self.busy_rounds,
            subscribers_joined: self.joined,
            subscribers_left: self.left,
            spawned: self.spawned,
            despawned: self.despawned,
            commands: self.commands,
            journaled: self.commands + self.spawned + self.despawned,
            uploads: self.uploads,
            new_uploads: self.new_uploads,
            uploaded_bytes: self.uploaded_bytes,
            new_upload_bytes: self.new_upload_bytes,
            api_errors: self.api_errors,
            first_api_error: self.first_api_error.clone(),
            rss_mb: at3(rss_mb),
            open_fds: at3(|x| x.open_fds),
            threads: at3(|x| x.threads),
            rss_slope_mb_per_min: fit(rss_mb),
            fds_slope_per_min: fit(|x| x.open_fds),
            threads_slope_per_min: fit(|x| x.threads),
            db_growth_bytes: growth(|x| x.db_used_bytes),
            db_file_growth_bytes: growth(|x| x.db_file_bytes),
            store_growth_bytes: growth(|x| x.store_bytes),
            db_bytes_per_command: db.map(|c| c[0]),
            db_bytes_per_uploaded_mb: db.map(|c| c[1] * 1e6),
            db_bytes_per_1k_ticks: db.map(|c| c[2] * 1e3),
            db_quiet_bytes_per_1k_ticks: (quiet_ticks > 0.0)
                .then(|| quiet_bytes / quiet_ticks * 1e3),
            quiet_ticks,
            store_bytes_per_new_upload_byte: (self.new_upload_bytes > 0)
                .then(|| growth(|x| x.store_bytes) as f64 / self.new_upload_bytes as f64),
            server_subscribers_after: last.server_subscribers,
            ticks: last.ticks - first.ticks,
            run,
            samples: s.clone(),
        }
    }
}

/// The Fox's hash (the public bundled asset) and the morph cube's, from `GET /v1/assets`.
async fn asset_hashes(t: &Target) -> Result<(String, Option<String>), BoxError> {
    let (status, v) = t.get_json("/v1/assets").await?;
    if status != 200 {
        return Err(format!("list assets: {status} {v}").into());
    }
    let hash = |name: &str| {
        v["assets"].as_array().and_then(|all| {
            all.iter()
                .find(|a| a["name"] == name)
                .and_then(|a| a["hash"].as_str())
                .map(str::to_owned)
        })
    };
    let fox = hash("Fox.glb").ok_or("the server has no Fox.glb asset")?;
    Ok((fox, hash("AnimatedMorphCube.glb")))
}

/// Waits until the scene's tick passes [`FIRST_STATE_SNAPSHOT_TICK`].
async fn past_first_state_snapshot(t: &Target, scene: &str) -> Result<(), BoxError> {
    loop {
        let (status, v) = t.get_json(&format!("/v1/scenes/{scene}")).await?;
        if status != 200 {
            return Err(format!("get scene: {status} {v}").into());
        }
        let tick = &v["tick"];
        let tick = tick.as_str().and_then(|s| s.parse().ok()).or(tick.as_u64());
        if tick.unwrap_or(0) >= FIRST_STATE_SNAPSHOT_TICK {
            return Ok(());
        }
        tokio::time::sleep(Duration::from_millis(250)).await;
    }
}

/// `share` of `n`, rounded, at least one when the share is not zero.
fn share(n: usize, share: f64) -> usize {
    if share <= 0.0 {
        0
    } else {
        ((n as f64 * share).round() as usize).max(1)
    }
}

/// A small BVH of two joints whose bone length and frames come from `n` and the generator,
/// so that each one is content the store does not hold (about 1 to 8 KB).
fn small_bvh(n: u64, rng: &mut StdRng) -> Vec<u8> {
    let frames = rng.random_range(20..140);
    let length = 10.0 + n as f64 * 0.001;
    let mut text = format!(
        "HIERARCHY\nROOT Hips\n{{\n\tOFFSET 0.0 0.0 0.0\n\tCHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation\n\tJOINT Spine\n\t{{\n\t\tOFFSET 0.0 {length:.3} 0.0\n\t\tCHANNELS 3 Zrotation Yrotation Xrotation\n\t\tEnd Site\n\t\t{{\n\t\t\tOFFSET 0.0 {length:.3} 0.0\n\t\t}}\n\t}}\n}}\nMOTION\nFrames: {frames}\nFrame Time: 0.033333\n"
    );
    for f in 0..frames {
        let a = f as f64 * 3.0;
        text.push_str(&format!(
            "0.0 {:.3} 0.0 {a:.2} 0.0 0.0 {:.2} 0.0 0.0\n",
            length * 2.0,
            -a / 2.0
        ));
    }
    text.into_bytes()
}

/// The database's bytes in use fitted by least squares as `c + a·journaled + b·new upload
/// bytes + r·ticks` over the samples: `[a, b, r]` (None when the columns cannot be told
/// apart, e.g. nothing was uploaded).
fn db_fit(samples: &[Sample]) -> Option<[f64; 3]> {
    let rows: Vec<Row> = samples
        .iter()
        .map(|x| {
            (
                [x.journaled as f64, x.new_upload_bytes as f64, x.ticks],
                x.db_used_bytes as f64,
            )
        })
        .collect();
    least_squares(&rows)
}

/// The database's growth in use and the ticks between consecutive samples of one quiet
/// round, summed.
fn quiet_growth(samples: &[Sample]) -> (f64, f64) {
    samples
        .windows(2)
        .filter(|w| w[0].quiet && w[1].quiet && w[0].round == w[1].round)
        .fold((0.0, 0.0), |(bytes, ticks), w| {
            (
                bytes + w[1].db_used_bytes as f64 - w[0].db_used_bytes as f64,
                ticks + w[1].ticks - w[0].ticks,
            )
        })
}

/// Prints the soak's figures: the load it carried, the three slopes, the database's growth.
fn print_soak(s: &SoakSummary) {
    let opt = |v: Option<f64>| v.map_or("n/a".into(), |v| format!("{v:.1}"));
    println!(
        "soak: {:.0} s, {} characters, {} subscribers; {} rounds ({} busy), {} subscribers joined, {} left, {} spawned, {} despawned, {} commands, {} uploads ({} new, {:.2} MB), {} API errors",
        s.seconds,
        s.characters,
        s.subscribers,
        s.churn_rounds,
        s.busy_rounds,
        s.subscribers_joined,
        s.subscribers_left,
        s.spawned,
        s.despawned,
        s.commands,
        s.uploads,
        s.new_uploads,
        s.uploaded_bytes as f64 / 1e6,
        s.api_errors
    );
    println!(
        "  RSS {:.1} / {:.1} / {:.1} MB, fds {:.0} / {:.0} / {:.0}, threads {:.0} / {:.0} / {:.0} (start / last {:.0} s / end)",
        s.rss_mb[0],
        s.rss_mb[1],
        s.rss_mb[2],
        s.open_fds[0],
        s.open_fds[1],
        s.open_fds[2],
        s.threads[0],
        s.threads[1],
        s.threads[2],
        s.slope_window_s
    );
    println!(
        "  slopes over the last {:.0} s: RSS {:.3} MB/min, fds {:.3}/min, threads {:.3}/min",
        s.slope_window_s, s.rss_slope_mb_per_min, s.fds_slope_per_min, s.threads_slope_per_min
    );
    println!(
        "  database: {} B in use more ({} B on disk), {} journaled, {:.0} ticks: {} B/command, {} B/uploaded MB, {} B/1k ticks (quiet rounds: {} B/1k ticks over {:.0}); asset store +{} B for {} B of new content; server subscribers after: {}",
        s.db_growth_bytes,
        s.db_file_growth_bytes,
        s.journaled,
        s.ticks,
        opt(s.db_bytes_per_command),
        opt(s.db_bytes_per_uploaded_mb),
        opt(s.db_bytes_per_1k_ticks),
        opt(s.db_quiet_bytes_per_1k_ticks),
        s.quiet_ticks,
        s.store_growth_bytes,
        s.new_upload_bytes,
        s.server_subscribers_after
    );
    println!(
        "  tick p50/p99 {:.2}/{:.2} ms (idle {:.2}/{:.2}), latency p99 {:.2} ms, frames ratio {:.3}, errors {}",
        s.run.tick_p50_ms,
        s.run.tick_p99_ms,
        s.run.idle_tick_p50_ms,
        s.run.idle_tick_p99_ms,
        s.run.latency_p99_ms,
        s.run.frames_ratio,
        s.run.errors
    );
    if let Some(e) = s.first_api_error.as_ref().or(s.run.first_error.as_ref()) {
        println!("  first error: {e}");
    }
}

/// The soak's plot: RSS, fds, threads and the database in use over minutes, each with its
/// fitted line over the slope window.
fn plot_soak(path: &Path, s: &SoakSummary) -> Result<(), BoxError> {
    let from = s.seconds - s.slope_window_s;
    let panel = |title: &str, unit: &str, f: &dyn Fn(&Sample) -> f64| {
        let points: Vec<(f64, f64)> = s.samples.iter().map(|x| (x.t_s / 60.0, f(x))).collect();
        let window: Vec<(f64, f64)> = points
            .iter()
            .copied()
            .filter(|p| p.0 * 60.0 >= from && p.0 * 60.0 <= s.seconds)
            .collect();
        let k = slope(&window);
        let fit = (window.len() >= 2 && k.is_finite()).then(|| {
            let n = window.len() as f64;
            let (mx, my) = window
                .iter()
                .fold((0.0, 0.0), |(a, b), p| (a + p.0 / n, b + p.1 / n));
            let (x0, x1) = (window[0].0, window[window.len() - 1].0);
            ((x0, my + k * (x0 - mx)), (x1, my + k * (x1 - mx)))
        });
        Panel {
            title: format!("{title} ({:.3} {unit}/min over the window)", k),
            unit: unit.to_owned(),
            points,
            fit,
        }
    };
    let panels = [
        panel("RSS", "MB", &|x| x.rss_bytes / 1e6),
        panel("open fds", "fds", &|x| x.open_fds),
        panel("threads", "threads", &|x| x.threads),
        panel("database in use", "MB", &|x| x.db_used_bytes as f64 / 1e6),
    ];
    let caption = format!(
        "rigstream-loadgen soak: {} characters, {} subscribers, {:.0} min",
        s.characters,
        s.subscribers,
        s.seconds / 60.0
    );
    plot_panels(path, &caption, &panels)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shares_round_and_keep_one_unless_zero() {
        assert_eq!(share(100, 0.1), 10);
        assert_eq!(share(10, 0.01), 1);
        assert_eq!(share(10, 0.0), 0);
    }

    #[test]
    fn small_bvhs_differ_and_stay_small() {
        let mut rng = StdRng::seed_from_u64(1);
        let (a, b) = (small_bvh(0, &mut rng), small_bvh(1, &mut rng));
        assert_ne!(a, b);
        assert!(a.len() < 10_000 && a.starts_with(b"HIERARCHY\n"));
    }
}
