//! `rigstream`: the command-line entry point. Each subcommand parses its arguments, calls
//! into the crate that does the work and prints the result; `serve` hands over to
//! `rigstream-service`.
//!
//! ```text
//! cargo run -p rigstream-cli -- asset inspect assets/Fox.glb --json
//! cargo run -p rigstream-cli -- asset pose assets/Fox.glb --clip Walk --time 0.3 --json
//! cargo run -p rigstream-cli -- render assets/demo.toml --time 2 --out frame.png
//! cargo run -p rigstream-cli -- serve --http 127.0.0.1:8080 --grpc 127.0.0.1:50051
//! cargo run -p rigstream-cli -- mocap clean assets/cmu_02_01_walk.bvh --unit-scale 0.056444 --filter '{"kind":"butterworth","cutoff_hz":8}' --out clean.bvh
//! cargo run -p rigstream-cli -- codec bench tests/assets/bvh/cmu_02_01_walk.bvh --unit-scale 0.0564 --hz 60 --profile exact
//! ```
//!
//! # Layout
//! - `asset_cmd.rs`: `asset inspect` and `asset pose` (JSON formats in `docs/cli-json.md`).
//! - `codec_cmd.rs`: `codec encode`, `codec decode` and `codec bench`.
//! - `codec_bench.rs`: the measurements of `codec bench` (sizes, error, times, baseline).
//! - `scenario_cmd.rs`: `scenario run`, `scenario hash`, `scenario diff` and
//!   `scenario validate`.
//! - `scenario_diff.rs`: `scenario diff`, the first tick and character where two runs part.
//! - `bench_cmd.rs`: `bench crowd`, `bench ragdoll` and `bench render`.
//! - `mocap_cmd.rs`: `mocap clean`: a take through a filter stack, exported as BVH.
//! - `render_cmd.rs`: `render`: a scenario or an asset to PNG or JPEG frames.
//! - `progress.rs`: progress bars of long commands (on a terminal only).

mod asset_cmd;
mod bench_cmd;
mod codec_bench;
mod codec_cmd;
mod mocap_cmd;
mod progress;
mod render_cmd;
mod scenario_cmd;
mod scenario_diff;

use clap::{Parser, Subcommand};

/// rigstream: character animation as a service.
#[derive(Debug, Parser)]
#[command(name = "rigstream", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Inspect and pose asset files (glTF, GLB, BVH).
    #[command(subcommand)]
    Asset(asset_cmd::AssetCommand),
    /// Encode, decode and measure pose streams.
    #[command(subcommand)]
    Codec(codec_cmd::CodecCommand),
    /// Run, hash and validate scenario files.
    #[command(subcommand)]
    Scenario(scenario_cmd::ScenarioCommand),
    /// Benchmarks of the simulation.
    #[command(subcommand)]
    Bench(bench_cmd::BenchCommand),
    /// Clean mocap takes: filter stacks with before/after figures, BVH export.
    #[command(subcommand)]
    Mocap(mocap_cmd::MocapCommand),
    /// Render frames of a scenario or an asset on the GPU (headless wgpu) to PNG/JPEG.
    Render(render_cmd::RenderArgs),
    /// Run the service: gRPC, HTTP/WebSocket, the demo scene (docs/service.md).
    Serve(rigstream_service::ServeArgs),
    /// Run a cluster's simulation role: own scenes through leases in the shared PostgreSQL
    /// store, answer their calls over NATS (deploy/README.md).
    Sim(rigstream_cluster::roles::RoleArgs),
    /// Run a cluster's stateless edge: the same API as `serve`, every scene reached on its
    /// owning sim over NATS (deploy/README.md).
    Edge(rigstream_cluster::roles::RoleArgs),
}

fn main() -> std::process::ExitCode {
    private_runtime_dir();
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) if e.use_stderr() => {
            let _ = e.print();
            // 64 = EX_USAGE: a bad flag or value.
            return std::process::ExitCode::from(64);
        }
        Err(e) => {
            let _ = e.print();
            return std::process::ExitCode::SUCCESS;
        }
    };
    let result = match cli.command {
        Command::Serve(args) => return rigstream_service::main(&args),
        Command::Sim(args) => return rigstream_cluster::roles::main_sim(&args),
        Command::Edge(args) => return rigstream_cluster::roles::main_edge(&args),
        Command::Asset(cmd) => asset_cmd::run(cmd),
        Command::Codec(cmd) => codec_cmd::run(cmd),
        Command::Scenario(cmd) => scenario_cmd::run(cmd),
        Command::Bench(cmd) => bench_cmd::run(cmd),
        Command::Mocap(cmd) => mocap_cmd::run(cmd),
        Command::Render(args) => render_cmd::run(args),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            // 65 = EX_DATAERR: the input file was wrong.
            std::process::ExitCode::from(65)
        }
    }
}

/// Points `XDG_RUNTIME_DIR` at a private directory when it is unset or unusable (not an
/// absolute path to a directory only its owner may enter): the Vulkan loader's window-system
/// probes print `error: XDG_RUNTIME_DIR is invalid or not set` on every GPU start otherwise,
/// which headless renders do not need. The directory is `rigstream-runtime-UID` in the
/// system's temporary directory, made 0700.
fn private_runtime_dir() {
    use std::os::unix::fs::{MetadataExt, PermissionsExt};
    let usable = std::env::var_os("XDG_RUNTIME_DIR")
        .map(std::path::PathBuf::from)
        .filter(|p| p.is_absolute())
        .and_then(|p| std::fs::metadata(p).ok())
        .is_some_and(|m| m.is_dir() && m.mode() & 0o077 == 0);
    if usable {
        return;
    }
    let uid = std::fs::metadata("/proc/self").map_or(0, |m| m.uid());
    let dir = std::env::temp_dir().join(format!("rigstream-runtime-{uid}"));
    if std::fs::create_dir_all(&dir).is_err()
        || std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700)).is_err()
    {
        return;
    }
    // SAFETY: called first thing in `main`, before any thread starts, so nothing reads the
    // environment concurrently.
    #[allow(unsafe_code)]
    unsafe {
        std::env::set_var("XDG_RUNTIME_DIR", &dir);
    }
}
