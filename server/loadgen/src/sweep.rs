//! One invocation: the flags checked, the server found or started, one run per scene size
//! (each printed as it ends), then the JSON and the plot.

use crate::BoxError;
use crate::cli::Args;
use crate::plot::plot;
use crate::report::{print_run, write_json};
use crate::run::one_run;
use crate::target::Target;

/// Runs every scene size of `args` against one server and writes what `--out` and `--plot`
/// ask for.
pub async fn sweep(args: Args) -> Result<(), BoxError> {
    let transport = args.check()?;
    let target = Target::from_args(&args).await?;
    let mut runs = Vec::new();
    for n in args.sizes() {
        let r = one_run(&target, &args, transport, n).await?;
        print_run(&r);
        runs.push(r);
    }
    if let Some(p) = &args.out {
        write_json(p, &runs)?;
    }
    if let Some(p) = &args.plot {
        plot(p, &runs)?;
    }
    Ok(())
}
