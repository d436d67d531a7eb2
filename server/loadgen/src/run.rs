//! One run: a scene of N characters, its idle baseline, M subscribers warmed up and then
//! measured, and the scene deleted again.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use rigstream_proto::v1 as pb;
use tokio::task::JoinHandle;

use crate::BoxError;
use crate::camera::{ViewerCamera, view};
use crate::cli::{Args, InterestKind, Transport};
use crate::displayed::DisplayedReport;
use crate::metrics_scrape::{Scrape, Window};
use crate::report::{RunSummary, ViewSummary};
use crate::subscriber::{Shared, SubStats, subscriber};
use crate::target::Target;

/// Subscribers are opened in groups of this many, a short pause between groups.
const CONNECT_BURST: usize = 50;

/// Runs one scene of `characters` (or the scenario file) through the idle baseline and the
/// measured phase.
pub async fn one_run(
    t: &Target,
    args: &Args,
    transport: Transport,
    characters: usize,
) -> Result<RunSummary, BoxError> {
    // A camera run replays the crowd afterwards: its assets must be there before it starts.
    let assets = if args.with_cameras() {
        Some(replay_assets()?)
    } else {
        None
    };
    let _bar = PhaseBar::start(args);
    // The scene, and the characters the server made of it.
    let scene = create_scene(t, args, characters).await?;
    let n = t.scene_characters(&scene).await?;
    // The idle baseline: the same scene with no subscribers.
    let idle = idle_baseline(t, args, &scene).await?;
    // The subscribers, given the warm-up to connect and settle.
    let subs = Subscribers::spawn(t, args, transport, &scene, n).await;
    tokio::time::sleep(Duration::from_secs_f64(args.warmup)).await;
    // The measured phase, then every subscriber stopped and its counters merged.
    let (measured, measure_start) = subs.measure(t, args.seconds, &scene).await?;
    let mut all = subs.join().await?;
    // Teardown: the scene goes, whatever the summary says.
    t.delete_scene(&scene).await;
    let mut summary = summarise(args, n, &idle, &measured, &all, measure_start);
    // A camera run: what the decoding viewers displayed, against the crowd replayed here.
    if let Some(assets) = assets {
        let samples = std::mem::take(&mut all.samples);
        let displayed = replay_displayed(args, characters, assets, samples).await?;
        summary.views = Some(view_summary(
            args,
            &all,
            measure_start,
            measured.seconds(),
            displayed,
        ));
    }
    Ok(summary)
}

/// The working directory's `assets/`, where the crowd's `Fox.glb` is for the replay.
fn replay_assets() -> Result<std::path::PathBuf, BoxError> {
    let assets = std::env::current_dir()?.join("assets");
    if !assets.join("Fox.glb").is_file() {
        return Err(format!(
            "--cameras replays the crowd for its exact poses and needs {}; run from the checkout",
            assets.join("Fox.glb").display()
        )
        .into());
    }
    Ok(assets)
}

/// The decoding viewers' displayed ticks measured against the crowd replayed from `assets`
/// (on a blocking thread: it simulates the whole crowd again).
async fn replay_displayed(
    args: &Args,
    characters: usize,
    assets: std::path::PathBuf,
    samples: Vec<crate::displayed::ViewerSamples>,
) -> Result<DisplayedReport, BoxError> {
    let text = crowd_for(args, characters);
    tokio::task::spawn_blocking(move || crate::displayed::measure(&text, &assets, &samples)).await?
}

/// Every viewer's bytes in each whole second of the measured phase, against the budget.
fn view_summary(
    args: &Args,
    all: &SubStats,
    measure_start: u64,
    seconds: f64,
    displayed: DisplayedReport,
) -> ViewSummary {
    // Whole seconds only: the first and last of the phase are partial.
    let whole = (measure_start + 1)..(measure_start + seconds.floor() as u64);
    let budget = args.view_budget.map(f64::from);
    let mut bytes: Vec<f64> = Vec::new();
    for viewer in &all.viewer_seconds {
        for s in whole.clone() {
            bytes.push(viewer.get(&s).copied().unwrap_or(0) as f64);
        }
    }
    bytes.sort_by(f64::total_cmp);
    let q = |p: f64| match bytes.len() {
        0 => 0.0,
        n => bytes[((n as f64 * p) as usize).min(n - 1)],
    };
    let mean = bytes.iter().sum::<f64>() / bytes.len().max(1) as f64;
    ViewSummary {
        budget_bytes_per_s: args.view_budget,
        viewer_windows: bytes.len(),
        window_bytes_p1: q(0.01),
        window_bytes_mean: mean,
        window_bytes_p99: q(0.99),
        window_bytes_max: bytes.last().copied().unwrap_or(0.0),
        window_ratio_p99: budget.map(|b| q(0.99) / b),
        window_ratio_max: budget.map(|b| bytes.last().copied().unwrap_or(0.0) / b),
        window_ratio_p1: budget.map(|b| q(0.01) / b),
        displayed,
    }
}

/// A progress bar over a run's timed phases (warm-up, idle baseline, warm-up, measured),
/// advanced by a task every 250 ms; drawn on a terminal only (`indicatif` draws nothing
/// otherwise).
struct PhaseBar {
    bar: indicatif::ProgressBar,
    ticker: JoinHandle<()>,
}

impl PhaseBar {
    fn start(args: &Args) -> Self {
        let total = 2.0 * args.warmup + 1.5 * args.seconds;
        let bar = indicatif::ProgressBar::with_draw_target(
            Some((total * 10.0).ceil() as u64),
            indicatif::ProgressDrawTarget::stderr(),
        );
        if let Ok(style) =
            indicatif::ProgressStyle::with_template("run [{bar:30}] {percent}% ({eta} left)")
        {
            bar.set_style(style.progress_chars("#>-"));
        }
        let (at, shown) = (Instant::now(), bar.clone());
        let ticker = tokio::spawn(async move {
            loop {
                shown.set_position((at.elapsed().as_secs_f64() * 10.0) as u64);
                tokio::time::sleep(Duration::from_millis(250)).await;
            }
        });
        Self { bar, ticker }
    }
}

impl Drop for PhaseBar {
    /// Stops the ticking and clears the bar (also when the run fails part way).
    fn drop(&mut self) {
        self.ticker.abort();
        self.bar.finish_and_clear();
    }
}

/// Creates the scene: the scenario file, or a seeded Fox crowd of `characters`.
async fn create_scene(t: &Target, args: &Args, characters: usize) -> Result<String, BoxError> {
    let scenario = match &args.scenario {
        Some(p) => std::fs::read_to_string(p)?,
        None => crowd_for(args, characters),
    };
    t.create_scene(&scenario).await
}

/// The crowd of this run: at the Fox's real size (0.75 m, scale 0.01) when subscribers have
/// cameras, since sizes on screen decide their tiers; at the file's units (75 m) otherwise,
/// as the earlier load figures were measured.
fn crowd_for(args: &Args, n: usize) -> String {
    crowd(n, if args.with_cameras() { 0.01 } else { 1.0 })
}

/// The side of the square a crowd of `n` walks in, metres: a quarter of a character per m².
pub fn crowd_side(n: usize) -> f64 {
    ((n as f64).sqrt() * 2.0).max(4.0)
}

/// A crowd of `n` foxes of `scale` metres per file unit walking in a square that grows with
/// the square root of `n`.
pub fn crowd(n: usize, scale: f64) -> String {
    let side = crowd_side(n);
    let scale = if scale == 1.0 {
        String::new()
    } else {
        format!("scale = {scale}\n")
    };
    format!(
        "seed = 1\ntick_rate = 60\n[[asset]]\nname = \"fox\"\nfile = \"Fox.glb\"\n{scale}[[crowd]]\nname = \"fox\"\nasset = \"fox\"\ncount = {n}\nclips = [\"Survey\", \"Walk\", \"Run\"]\narea = [{side}, {side}]\nspeed = [0.8, 1.2]\n"
    )
}

/// After the warm-up, half the measured time with no subscribers.
async fn idle_baseline(t: &Target, args: &Args, scene: &str) -> Result<Window, BoxError> {
    tokio::time::sleep(Duration::from_secs_f64(args.warmup)).await;
    let before = Scrape::take(t).await?;
    tokio::time::sleep(Duration::from_secs_f64(args.seconds / 2.0)).await;
    let after = Scrape::take(t).await?;
    Ok(Window {
        before,
        after,
        scene: scene.to_owned(),
    })
}

/// The running subscribers of one run.
struct Subscribers {
    shared: Arc<Shared>,
    tasks: Vec<JoinHandle<SubStats>>,
}

impl Subscribers {
    /// Opens `--subscribers` subscribers, every `decode_every`-th one decoding in full.
    async fn spawn(
        t: &Target,
        args: &Args,
        transport: Transport,
        scene: &str,
        characters: usize,
    ) -> Self {
        let shared = Arc::new(Shared {
            http: t.http.clone(),
            grpc: t.grpc.clone(),
            token: t.token.clone(),
            transport,
            measuring: AtomicBool::new(false),
            stop: AtomicBool::new(false),
            start: Instant::now(),
            per_viewer_seconds: args.with_cameras(),
            error_ticks: args.error_ticks,
        });
        let (profile, every) = (args.profile(), args.decode_every());
        let mut tasks = Vec::new();
        for i in 0..args.subscribers {
            let camera = args
                .with_cameras()
                .then(|| ViewerCamera::in_crowd(i, characters));
            let req = pb::SubscribeRequest {
                scene_id: scene.to_owned(),
                rate_divisor: args.rate,
                profile,
                ..subscription(args, i, characters, camera)
            };
            tasks.push(tokio::spawn(subscriber(
                shared.clone(),
                req,
                i % every == 0,
                camera,
            )));
            if i % CONNECT_BURST == CONNECT_BURST - 1 {
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
        }
        Self { shared, tasks }
    }

    /// Counts frames for `seconds`; the window and the second of the run's clock it began.
    async fn measure(
        &self,
        t: &Target,
        seconds: f64,
        scene: &str,
    ) -> Result<(Window, u64), BoxError> {
        let before = Scrape::take(t).await?;
        self.shared.measuring.store(true, Ordering::Relaxed);
        let measure_start = self.shared.start.elapsed().as_secs();
        tokio::time::sleep(Duration::from_secs_f64(seconds)).await;
        self.shared.measuring.store(false, Ordering::Relaxed);
        let after = Scrape::take(t).await?;
        let scene = scene.to_owned();
        Ok((
            Window {
                before,
                after,
                scene,
            },
            measure_start,
        ))
    }

    /// Stops every subscriber and merges their counters.
    async fn join(self) -> Result<SubStats, BoxError> {
        self.shared.stop.store(true, Ordering::Relaxed);
        let mut all = SubStats::default();
        for task in self.tasks {
            all.merge(task.await?);
        }
        Ok(all)
    }
}

/// Subscriber `i`'s interest and view: with `--view-budget` the whole scene and its camera as
/// the view; with a camera and `--interest-kind sphere`, a sphere of about `--interest`
/// characters around the camera; otherwise as [`interest`] draws it.
fn subscription(
    args: &Args,
    i: usize,
    characters: usize,
    camera: Option<ViewerCamera>,
) -> pb::SubscribeRequest {
    match (camera, args.view_budget) {
        (Some(c), Some(budget)) => pb::SubscribeRequest {
            view: Some(view(c, budget)),
            ..Default::default()
        },
        (Some(c), None) if args.interest_kind == InterestKind::Sphere => pb::SubscribeRequest {
            interest: Some(pb::Sphere {
                center: Some(pb::Vec3 {
                    x: c.position.x,
                    y: 0.0,
                    z: c.position.z,
                }),
                ..sphere(i, args.interest, characters)
            }),
            ..Default::default()
        },
        _ => interest(args.interest_kind, i, args.interest, characters),
    }
}

/// Subscriber `i`'s interest of about `k` of `characters` characters, drawn as `kind` says
/// (the request's `character_ids` or `interest` fields).
fn interest(kind: InterestKind, i: usize, k: usize, characters: usize) -> pb::SubscribeRequest {
    match kind {
        InterestKind::Consecutive => pb::SubscribeRequest {
            character_ids: interest_set(i, k, characters),
            ..Default::default()
        },
        InterestKind::Random => pb::SubscribeRequest {
            character_ids: random_set(i, k, characters),
            ..Default::default()
        },
        InterestKind::Sphere => pb::SubscribeRequest {
            interest: Some(sphere(i, k, characters)),
            ..Default::default()
        },
    }
}

/// `k` distinct ids of `characters`, drawn from a generator seeded with `i` (sorted; all when
/// `k` covers the crowd).
fn random_set(i: usize, k: usize, characters: usize) -> Vec<u64> {
    use rand::SeedableRng;
    if k == 0 || k >= characters {
        return Vec::new();
    }
    let mut rng = rand::rngs::StdRng::seed_from_u64(i as u64);
    let mut ids: Vec<u64> = rand::seq::index::sample(&mut rng, characters, k)
        .into_iter()
        .map(|x| x as u64)
        .collect();
    ids.sort_unstable();
    ids
}

/// A sphere holding `k` of the [`crowd`]'s characters on average: the crowd spreads `n`
/// characters over a square of side 2√n (a quarter per m²), so πr²/4 = k; its centre is a
/// point of the square drawn from a generator seeded with `i`.
fn sphere(i: usize, k: usize, characters: usize) -> pb::Sphere {
    use rand::{RngExt, SeedableRng};
    let side = crowd_side(characters) as f32;
    let mut rng = rand::rngs::StdRng::seed_from_u64(i as u64);
    let mut coordinate = || (rng.random::<f32>() - 0.5) * side;
    let (x, z) = (coordinate(), coordinate());
    pb::Sphere {
        center: Some(pb::Vec3 { x, y: 0.0, z }),
        radius: (4.0 * k.max(1) as f32 / std::f32::consts::PI).sqrt(),
    }
}

/// Subscriber `i`'s interest set: `interest` consecutive character ids from `i * interest`
/// (wrapping), or all characters (empty) when it covers the scene.
fn interest_set(i: usize, interest: usize, characters: usize) -> Vec<u64> {
    if interest == 0 || interest >= characters {
        Vec::new()
    } else {
        (0..interest)
            .map(|k| ((i * interest + k) % characters) as u64)
            .collect()
    }
}

/// The summary of the run's phases and its subscribers' counters.
pub fn summarise(
    args: &Args,
    characters: usize,
    idle: &Window,
    measured: &Window,
    all: &SubStats,
    measure_start: u64,
) -> RunSummary {
    let secs = measured.seconds();
    let lat = &all.latency_us;
    let ms = |us: u64| us as f64 / 1000.0;
    let expected = args.subscribers as f64 * 60.0 / f64::from(args.rate.max(1));
    let frames_per_s = all.frames as f64 / secs;
    RunSummary {
        characters,
        subscribers: args.subscribers,
        interest: args.interest,
        transport: args.transport.clone(),
        profile: args.profile.clone(),
        rate_divisor: args.rate,
        seconds: secs,
        decoded_subscribers: args.subscribers.div_ceil(args.decode_every()),
        idle_tick_p50_ms: idle.tick_ms(0.5),
        idle_tick_p99_ms: idle.tick_ms(0.99),
        idle_server_cpu_cores: idle.server_cpu_cores(),
        tick_p50_ms: measured.tick_ms(0.5),
        tick_p99_ms: measured.tick_ms(0.99),
        latency_p50_ms: ms(lat.value_at_quantile(0.5)),
        latency_p99_ms: ms(lat.value_at_quantile(0.99)),
        latency_max_ms: ms(lat.max()),
        frames_per_s,
        bytes_per_s: all.bytes as f64 / secs,
        expected_frames_per_s: expected,
        frames_ratio: if expected > 0.0 {
            frames_per_s / expected
        } else {
            1.0
        },
        skipped_ticks: all.skipped,
        resyncs: all.resyncs,
        server_frames_dropped: measured.counter_delta("rigstream_frames_dropped_total"),
        server_resyncs: measured.counter_delta("rigstream_resyncs_total"),
        server_frames_built_per_s: measured.counter_delta("rigstream_frames_built_total") / secs,
        server_frames_sent_per_s: measured.counter_delta("rigstream_frames_sent_total") / secs,
        errors: all.errors,
        first_error: all.first_error.clone(),
        decoded_frames: all.decoded_frames,
        server_cpu_cores: measured.server_cpu_cores(),
        loadgen_cpu_cores: measured.own_cpu_cores(),
        latency_p99_per_second_ms: all
            .per_second
            .range(measure_start..)
            .map(|(_, h)| ms(h.value_at_quantile(0.99)))
            .collect(),
        views: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn random_sets_are_seeded_distinct_and_overlap_and_spheres_hold_k_on_average() {
        let a = random_set(1, 100, 10_000);
        assert_eq!(a, random_set(1, 100, 10_000), "seeded");
        assert_eq!(a.len(), 100);
        assert!(a.windows(2).all(|w| w[0] < w[1]), "sorted and distinct");
        assert!(a.iter().all(|&id| id < 10_000));
        let sets: Vec<Vec<u64>> = (0..1000).map(|i| random_set(i, 100, 10_000)).collect();
        let distinct: std::collections::BTreeSet<&Vec<u64>> = sets.iter().collect();
        assert_eq!(distinct.len(), 1000, "random sets do not repeat");
        let overlap = sets[0].iter().filter(|id| sets[1].contains(id)).count();
        assert!(overlap < 20, "about one id in common: {overlap}");
        let s = sphere(3, 100, 10_000);
        // πr²/4 = 100 characters at the crowd's density.
        let area = std::f32::consts::PI * s.radius * s.radius / 4.0;
        assert!((area - 100.0).abs() < 0.01, "{area}");
        let c = s.center.unwrap();
        assert!(
            c.x.abs() <= 100.0 && c.z.abs() <= 100.0,
            "inside the 200 m square"
        );
        assert!(
            interest(InterestKind::Sphere, 0, 100, 10_000)
                .interest
                .is_some()
        );
    }

    #[test]
    fn interest_sets_wrap_around_the_scene_and_cover_it_when_as_large() {
        assert_eq!(interest_set(0, 3, 10), vec![0, 1, 2]);
        assert_eq!(interest_set(3, 3, 10), vec![9, 0, 1]);
        assert!(interest_set(1, 10, 10).is_empty());
        assert!(interest_set(1, 0, 10).is_empty());
    }
}
