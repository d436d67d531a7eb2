//! `rigstream`: the command-line entry point. Each subcommand parses its arguments, calls
//! into the crate that does the work and prints the result; `serve` hands over to
//! `rigstream-service`.
//!
//! ```text
//! cargo run -p rigstream-cli -- asset inspect assets/Fox.glb --json
//! cargo run -p rigstream-cli -- asset pose assets/Fox.glb --clip Walk --time 0.3 --json
//! cargo run -p rigstream-cli -- render assets/demo.toml --time 2 --out frame.png
//! cargo run -p rigstream-cli -- serve --http 127.0.0.1:8080 --grpc 127.0.0.1:50051
//! cargo run -p rigstream-cli -- codec bench tests/assets/bvh/cmu_02_01_walk.bvh --unit-scale 0.0564 --hz 60 --profile exact
//! ```
//!
//! # Layout
//! - `asset_cmd.rs`: `asset inspect` and `asset pose` (JSON formats in `docs/cli-json.md`).
//! - `codec_cmd.rs`: `codec encode`, `codec decode` and `codec bench`.
//! - `codec_bench.rs`: the measurements of `codec bench` (sizes, error, times, baseline).
//! - `scenario_cmd.rs`: `scenario run`, `scenario hash` and `scenario validate`.
//! - `scenario_diff.rs`: `scenario diff`, the first tick and character where two runs part.
//! - `bench_cmd.rs`: `bench crowd`, `bench ragdoll` and `bench render`.
//! - `render_cmd.rs`: `render`: a scenario or an asset to PNG or JPEG frames.

mod asset_cmd;
mod bench_cmd;
mod codec_bench;
mod codec_cmd;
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
    /// Render frames of a scenario or an asset on the GPU (headless wgpu) to PNG/JPEG.
    Render(render_cmd::RenderArgs),
    /// Run the service: gRPC, HTTP/WebSocket, the demo scene (docs/service.md).
    Serve(rigstream_service::ServeArgs),
}

fn main() -> std::process::ExitCode {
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
        Command::Asset(cmd) => asset_cmd::run(cmd),
        Command::Codec(cmd) => codec_cmd::run(cmd),
        Command::Scenario(cmd) => scenario_cmd::run(cmd),
        Command::Bench(cmd) => bench_cmd::run(cmd),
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
