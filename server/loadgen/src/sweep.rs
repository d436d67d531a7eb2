//! One invocation: the flags checked, the server found or started, one run per scene size
//! (each printed as it ends), the thresholds checked against every run, then the JSON and the
//! plot.

use std::time::SystemTime;

use crate::BoxError;
use crate::cli::Args;
use crate::plot::plot;
use crate::report::{Document, FORMAT, print_run, rfc3339_utc, write_json};
use crate::run::one_run;
use crate::target::Target;
use crate::threshold::{check_all, check_table};

/// How an invocation whose runs all completed ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Every threshold held in every run (or none was given).
    Passed,
    /// Some threshold failed in some run (the check table says which).
    ThresholdFailed,
}

/// Runs every scene size of `args` against one server, checks every `--threshold` against
/// every run, prints the check table, and writes what `--out` and `--plot` ask for.
pub async fn sweep(args: Args) -> Result<Verdict, BoxError> {
    let started_at = rfc3339_utc(SystemTime::now());
    let transport = args.check()?;
    let target = Target::from_args(&args).await?;
    let mut runs = Vec::new();
    for n in args.sizes() {
        let r = one_run(&target, &args, transport, n).await?;
        print_run(&r);
        runs.push(r);
    }
    let outcomes = check_all(&args.threshold, &runs);
    if !outcomes.is_empty() {
        println!("{}", check_table(&outcomes));
    }
    let passed = outcomes.iter().all(|o| o.pass);
    if let Some(p) = &args.out {
        let doc = Document {
            format: FORMAT,
            loadgen_version: env!("CARGO_PKG_VERSION"),
            server_version: target.version.as_deref(),
            started_at: &started_at,
            config: &args,
            passed,
            thresholds: &outcomes,
            runs: &runs,
        };
        write_json(p, &doc)?;
    }
    if let Some(p) = &args.plot {
        plot(p, &runs)?;
    }
    Ok(if passed {
        Verdict::Passed
    } else {
        Verdict::ThresholdFailed
    })
}
