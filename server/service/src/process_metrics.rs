//! The process's own metrics in Prometheus' standard names, read from `/proc/self` at each
//! scrape (Linux; elsewhere they are left out): `process_cpu_seconds_total`,
//! `process_resident_memory_bytes`, `process_virtual_memory_bytes`, `process_open_fds`,
//! `process_threads` and `process_start_time_seconds`.

use prometheus_client::collector::Collector;
use prometheus_client::encoding::{DescriptorEncoder, EncodeMetric};
use prometheus_client::metrics::counter::ConstCounter;
use prometheus_client::metrics::gauge::ConstGauge;

/// Clock ticks per second of `/proc/self/stat`'s times (`USER_HZ`, 100 on every Linux
/// platform Rust targets).
const USER_HZ: f64 = 100.0;

/// Reads the process's numbers at each scrape.
#[derive(Debug, Default)]
pub struct ProcessCollector;

/// One scrape's numbers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProcessStats {
    /// User plus system CPU seconds.
    pub cpu_seconds: f64,
    /// Resident set size, bytes.
    pub resident_bytes: f64,
    /// Virtual memory size, bytes.
    pub virtual_bytes: f64,
    /// Threads.
    pub threads: f64,
    /// Start time, seconds since the Unix epoch.
    pub start_time_s: f64,
    /// Open file descriptors.
    pub open_fds: f64,
}

impl ProcessStats {
    /// The numbers of this process now; `None` where `/proc` cannot be read.
    pub fn read() -> Option<ProcessStats> {
        let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
        let status = std::fs::read_to_string("/proc/self/status").ok()?;
        let boot = boot_time_s()?;
        let open_fds = std::fs::read_dir("/proc/self/fd").ok()?.count() as f64;
        let mut s = parse_stat(&stat, boot, open_fds)?;
        s.resident_bytes = status_kib(&status, "VmRSS:")? * 1024.0;
        s.virtual_bytes = status_kib(&status, "VmSize:")? * 1024.0;
        Some(s)
    }
}

/// A `NAME: N kB` line of `/proc/self/status`, in KiB.
fn status_kib(status: &str, name: &str) -> Option<f64> {
    status
        .lines()
        .find_map(|l| l.strip_prefix(name))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
}

/// `/proc/self/stat` fields after the command name (which may hold spaces and parentheses,
/// so the line is split after its last `)`): utime 14, stime 15, threads 20, starttime 22
/// (1-based, as proc(5) numbers them). Memory comes from `/proc/self/status` (in KiB, so no
/// page size is needed).
fn parse_stat(stat: &str, boot_s: f64, open_fds: f64) -> Option<ProcessStats> {
    let rest = &stat[stat.rfind(')')? + 2..];
    let f: Vec<f64> = rest
        .split_whitespace()
        .map(|v| v.parse().unwrap_or(0.0))
        .collect();
    // `rest` starts at field 3 (state).
    let field = |n: usize| f.get(n - 3).copied();
    Some(ProcessStats {
        cpu_seconds: (field(14)? + field(15)?) / USER_HZ,
        threads: field(20)?,
        start_time_s: boot_s + field(22)? / USER_HZ,
        virtual_bytes: 0.0,
        resident_bytes: 0.0,
        open_fds,
    })
}

/// The system's boot time (`btime` of `/proc/stat`).
fn boot_time_s() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/stat").ok()?;
    stat.lines()
        .find_map(|l| l.strip_prefix("btime "))
        .and_then(|v| v.trim().parse().ok())
}

impl Collector for ProcessCollector {
    fn encode(&self, mut encoder: DescriptorEncoder) -> Result<(), std::fmt::Error> {
        let Some(s) = ProcessStats::read() else {
            return Ok(());
        };
        let cpu = ConstCounter::new(s.cpu_seconds);
        cpu.encode(encoder.encode_descriptor(
            "process_cpu_seconds_total",
            "Total user and system CPU time spent in seconds",
            None,
            cpu.metric_type(),
        )?)?;
        for (name, help, v) in [
            (
                "process_resident_memory_bytes",
                "Resident memory size in bytes",
                s.resident_bytes,
            ),
            (
                "process_virtual_memory_bytes",
                "Virtual memory size in bytes",
                s.virtual_bytes,
            ),
            (
                "process_open_fds",
                "Number of open file descriptors",
                s.open_fds,
            ),
            (
                "process_threads",
                "Number of OS threads in the process",
                s.threads,
            ),
            (
                "process_start_time_seconds",
                "Start time of the process since unix epoch in seconds",
                s.start_time_s,
            ),
        ] {
            let g = ConstGauge::new(v);
            g.encode(encoder.encode_descriptor(name, help, None, g.metric_type())?)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stat_lines_parse_past_a_command_name_with_spaces_and_parentheses() {
        let line = "4242 (rig (stream) x) S 1 4242 4242 0 -1 4194560 100 0 0 0 250 50 0 0 20 0 17 0 1000 123456789 300 18446744073709551615";
        let s = parse_stat(line, 1_700_000_000.0, 9.0).unwrap();
        assert_eq!(s.cpu_seconds, 3.0);
        assert_eq!(s.threads, 17.0);
        assert_eq!(s.start_time_s, 1_700_000_010.0);
        assert_eq!(s.open_fds, 9.0);
        let status = "Name:\trigstream\nVmSize:\t  123456 kB\nVmRSS:\t    3000 kB\n";
        assert_eq!(status_kib(status, "VmRSS:"), Some(3000.0));
        assert_eq!(status_kib(status, "VmSize:"), Some(123_456.0));
    }

    #[test]
    fn this_process_reads_its_own_numbers() {
        let s = ProcessStats::read().expect("/proc on Linux");
        assert!(
            s.resident_bytes > 0.0 && s.threads >= 1.0 && s.open_fds >= 3.0,
            "{s:?}"
        );
    }
}
