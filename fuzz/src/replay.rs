//! The corpus replay: every file of a corpus folder through its target, each on its own
//! thread so that a panic is reported with the file that caused it and an input that does
//! not return within [`INPUT_DEADLINE`] is reported as a hang instead of stalling the run.

use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::Duration;

use crate::Target;

/// How long one input may run before the replay calls it a hang. Far above what any input
/// takes (the slowest seeds return in well under a second); an input that needs this long
/// is a bug in a cap, not a slow machine.
pub const INPUT_DEADLINE: Duration = Duration::from_secs(120);

/// The stack of each input's thread: libFuzzer's main thread's (8 MiB), so deep nesting
/// that passes under the fuzzer passes here too.
const STACK_BYTES: usize = 8 << 20;

/// An input its target failed on.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Failure {
    /// The corpus file.
    pub file: PathBuf,
    /// The panic's message, or that the input did not return in time.
    pub why: String,
}

impl fmt::Display for Failure {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.file.display(), self.why)
    }
}

/// Runs every file of `dir` (sorted by name, not recursing) through `target`, each within
/// `deadline`; returns how many inputs ran and the ones that failed.
///
/// # Errors
/// When `dir` or one of its files cannot be read.
pub fn replay_corpus(
    dir: &Path,
    target: Target,
    deadline: Duration,
) -> std::io::Result<(usize, Vec<Failure>)> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)?
        .map(|e| e.map(|e| e.path()))
        .collect::<Result<_, _>>()?;
    files.retain(|f| f.is_file());
    files.sort();
    let mut failures = Vec::new();
    for file in &files {
        let data = std::fs::read(file)?;
        if let Err(why) = run_one(target, data, deadline) {
            failures.push(Failure {
                file: file.clone(),
                why,
            });
        }
    }
    Ok((files.len(), failures))
}

/// One input on its own thread: `Err` with the panic's message or the hang.
fn run_one(target: Target, data: Vec<u8>, deadline: Duration) -> Result<(), String> {
    let (done, finished) = mpsc::channel();
    let worker = std::thread::Builder::new()
        .name("fuzz-replay".into())
        .stack_size(STACK_BYTES)
        .spawn(move || {
            target(&data);
            let _ = done.send(());
        })
        .map_err(|e| format!("cannot start a thread: {e}"))?;
    match finished.recv_timeout(deadline) {
        Ok(()) => worker.join().map_err(|p| panic_message(&*p)),
        // The sender dropped without sending: the target panicked.
        Err(mpsc::RecvTimeoutError::Disconnected) => Err(worker.join().map_or_else(
            |p| panic_message(&*p),
            |()| "ended without finishing".into(),
        )),
        // The thread is left running; the replay fails anyway.
        Err(mpsc::RecvTimeoutError::Timeout) => Err(format!(
            "did not return within {} s (a hang, or a cap that does not hold)",
            deadline.as_secs_f32()
        )),
    }
}

/// The message of a panic's payload.
fn panic_message(p: &(dyn std::any::Any + Send)) -> String {
    let msg = p
        .downcast_ref::<&str>()
        .map(|s| (*s).to_owned())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a panic without a message".into());
    format!("panicked: {msg}")
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A fresh folder under the system's temporary one.
    fn corpus(name: &str, files: &[(&str, &[u8])]) -> PathBuf {
        let dir =
            std::env::temp_dir().join(format!("rigstream-fuzz-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        for (f, data) in files {
            std::fs::write(dir.join(f), data).unwrap();
        }
        dir
    }

    fn panics_on_boom(data: &[u8]) {
        assert!(data != b"boom", "the target panicked on purpose");
    }

    fn sleeps_on_slow(data: &[u8]) {
        if data == b"slow" {
            std::thread::sleep(Duration::from_secs(2));
        }
    }

    #[test]
    fn a_panicking_input_is_reported_with_its_file_and_message() {
        let dir = corpus("panic", &[("a_fine", b"fine"), ("b_boom", b"boom")]);
        let (ran, failures) = replay_corpus(&dir, panics_on_boom, INPUT_DEADLINE).unwrap();
        assert_eq!(ran, 2);
        assert_eq!(failures.len(), 1, "{failures:?}");
        assert_eq!(failures[0].file, dir.join("b_boom"));
        assert!(
            failures[0].why.contains("the target panicked on purpose"),
            "{}",
            failures[0]
        );
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn an_input_past_the_deadline_is_reported_as_a_hang() {
        let dir = corpus("hang", &[("fast", b"fast"), ("slow", b"slow")]);
        let (ran, failures) =
            replay_corpus(&dir, sleeps_on_slow, Duration::from_millis(200)).unwrap();
        assert_eq!(ran, 2);
        assert_eq!(failures.len(), 1, "{failures:?}");
        assert!(
            failures[0].why.contains("did not return within"),
            "{}",
            failures[0]
        );
        std::fs::remove_dir_all(dir).unwrap();
    }
}
