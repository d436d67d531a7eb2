//! A throwaway PostgreSQL cluster for tests and benchmarks: `initdb` in a temporary
//! directory, `pg_ctl start` on a free loopback port, stopped and removed on drop.
//!
//! PostgreSQL refuses to run as root, so as root (CI) the cluster's directory is given to the
//! `postgres` user and its commands run through `runuser -u postgres`. The server binaries
//! are found in `RIGSTREAM_PG_BIN`, else in the newest `/usr/lib/postgresql/*/bin`.

use std::path::{Path, PathBuf};
use std::process::Command;

/// A running throwaway cluster.
#[derive(Debug)]
pub struct PgCluster {
    dir: PathBuf,
    bin: PathBuf,
    port: u16,
    run_as: Option<String>,
    /// Listen addresses besides loopback (comma separated), for clients in another network
    /// namespace.
    also_listen: String,
}

fn bin_dir() -> Result<PathBuf, String> {
    if let Ok(p) = std::env::var("RIGSTREAM_PG_BIN") {
        return Ok(PathBuf::from(p));
    }
    let mut found: Vec<(u32, PathBuf)> = std::fs::read_dir("/usr/lib/postgresql")
        .map_err(|e| {
            format!(
                "PostgreSQL's server binaries are not installed (/usr/lib/postgresql: {e}); \
                 ./test.sh installs them, or set RIGSTREAM_PG_BIN"
            )
        })?
        .filter_map(|d| {
            let d = d.ok()?;
            let version = d.file_name().to_str()?.parse().ok()?;
            let bin = d.path().join("bin");
            bin.join("initdb").exists().then_some((version, bin))
        })
        .collect();
    found.sort();
    found
        .pop()
        .map(|(_, b)| b)
        .ok_or_else(|| "no /usr/lib/postgresql/*/bin/initdb; ./test.sh installs it".into())
}

fn free_port() -> Result<u16, String> {
    let l = std::net::TcpListener::bind("127.0.0.1:0").map_err(|e| format!("free port: {e}"))?;
    Ok(l.local_addr().map_err(|e| e.to_string())?.port())
}

fn is_root() -> bool {
    Command::new("id")
        .arg("-u")
        .output()
        .is_ok_and(|o| String::from_utf8_lossy(&o.stdout).trim() == "0")
}

impl PgCluster {
    /// Makes and starts a cluster (about a second).
    ///
    /// # Errors
    /// What failed, with `initdb`'s or `pg_ctl`'s output.
    pub fn start() -> Result<PgCluster, String> {
        Self::start_reachable_from("", "")
    }

    /// [`PgCluster::start`] listening on `addr` too (an address of this machine, e.g. the
    /// host end of a veth pair) and trusting clients of `net` (CIDR), for a client in a test's
    /// own network namespace.
    ///
    /// # Errors
    /// As [`PgCluster::start`].
    pub fn start_reachable_from(addr: &str, net: &str) -> Result<PgCluster, String> {
        let bin = bin_dir()?;
        let dir = std::env::temp_dir().join(format!(
            "rigstream-pg-{}-{}",
            std::process::id(),
            free_port()?
        ));
        std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        let run_as = is_root().then(|| "postgres".to_owned());
        if run_as.is_some() {
            let status = Command::new("chown")
                .args(["-R", "postgres:postgres"])
                .arg(&dir)
                .status()
                .map_err(|e| format!("chown: {e}"))?;
            if !status.success() {
                return Err(format!("chown postgres {} failed", dir.display()));
            }
        }
        let mut cluster = PgCluster {
            dir,
            bin,
            port: 0,
            run_as,
            also_listen: addr.to_owned(),
        };
        let data = cluster.data_dir();
        cluster.run(
            "initdb",
            &[
                "-D",
                &data,
                "-A",
                "trust",
                "-U",
                "postgres",
                "-E",
                "UTF8",
                "--locale=C",
                "--no-sync",
            ],
        )?;
        if !net.is_empty() {
            let hba = cluster.dir.join("data/pg_hba.conf");
            let mut text =
                std::fs::read_to_string(&hba).map_err(|e| format!("{}: {e}", hba.display()))?;
            text.push_str(&format!("host all all {net} trust\n"));
            std::fs::write(&hba, text).map_err(|e| format!("{}: {e}", hba.display()))?;
        }
        cluster.port = free_port()?;
        cluster.start_server()?;
        Ok(cluster)
    }

    fn data_dir(&self) -> String {
        self.dir.join("data").display().to_string()
    }

    fn run(&self, tool: &str, args: &[&str]) -> Result<(), String> {
        let exe = self.bin.join(tool);
        let mut cmd = match &self.run_as {
            Some(user) => {
                let mut c = Command::new("runuser");
                c.args(["-u", user, "--"]).arg(&exe);
                c
            }
            None => Command::new(&exe),
        };
        let out = cmd
            .args(args)
            .current_dir(&self.dir)
            .output()
            .map_err(|e| format!("{}: {e}", exe.display()))?;
        if out.status.success() {
            Ok(())
        } else {
            Err(format!(
                "{tool} failed: {}{}",
                String::from_utf8_lossy(&out.stdout),
                String::from_utf8_lossy(&out.stderr)
            ))
        }
    }

    fn start_server(&self) -> Result<(), String> {
        let listen = if self.also_listen.is_empty() {
            "127.0.0.1".to_owned()
        } else {
            format!("'127.0.0.1,{}'", self.also_listen)
        };
        let opts = format!(
            "-p {} -k {} -c listen_addresses={listen} -F -c max_connections=200",
            self.port,
            self.dir.display()
        );
        let log = self.dir.join("server.log").display().to_string();
        self.run(
            "pg_ctl",
            &[
                "-D",
                &self.data_dir(),
                "-o",
                &opts,
                "-l",
                &log,
                "-w",
                "start",
            ],
        )
        .map_err(|e| format!("{e}\nserver log: {}", self.log()))
    }

    /// The server's log so far.
    pub fn log(&self) -> String {
        std::fs::read_to_string(self.dir.join("server.log")).unwrap_or_default()
    }

    /// The loopback port it listens on.
    pub fn port(&self) -> u16 {
        self.port
    }

    /// The cluster's directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// A connection string for database `db`.
    pub fn url(&self, db: &str) -> String {
        format!(
            "host=127.0.0.1 port={} user=postgres dbname={db} connect_timeout=5",
            self.port
        )
    }

    /// Creates an empty database and returns its connection string.
    ///
    /// # Errors
    /// The server's message.
    pub fn create_database(&self, name: &str) -> Result<String, String> {
        let mut c = postgres::Client::connect(&self.url("postgres"), postgres::NoTls)
            .map_err(|e| format!("connect: {e}"))?;
        c.batch_execute(&format!("CREATE DATABASE \"{name}\""))
            .map_err(|e| format!("CREATE DATABASE {name}: {e}"))?;
        Ok(self.url(name))
    }

    /// Stops the server at once (`pg_ctl stop -m immediate`), keeping its files.
    ///
    /// # Errors
    /// `pg_ctl`'s output.
    pub fn stop(&self) -> Result<(), String> {
        self.run(
            "pg_ctl",
            &["-D", &self.data_dir(), "-m", "immediate", "-w", "stop"],
        )
    }

    /// Starts a stopped server again on the same port.
    ///
    /// # Errors
    /// `pg_ctl`'s output.
    pub fn restart(&self) -> Result<(), String> {
        self.start_server()
    }
}

impl Drop for PgCluster {
    fn drop(&mut self) {
        let _ = self.stop();
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}
