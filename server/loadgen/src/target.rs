//! The server under test: started here (`--serve`) or named by its addresses, always on
//! loopback, and the calls of its JSON API a run makes.

use std::path::{Path, PathBuf};

use tokio::io::AsyncBufReadExt;

use crate::BoxError;
use crate::cli::Args;

/// A server to load: its addresses, a control token, and its process when there is one.
pub struct Target {
    /// Plain HTTP/1.1 to the server; connections are pooled between calls.
    client: reqwest::Client,
    /// The HTTP listener, `host:port` (JSON API, WebSocket, /metrics).
    pub http: String,
    /// The gRPC listener, `host:port`.
    pub grpc: String,
    /// A control-scope bearer token.
    pub token: String,
    /// The server's process id, for its CPU use (`/proc/<pid>/stat`).
    pub pid: Option<u32>,
    /// The server's version when it tells one: a `version` in its listening line, else
    /// `BIN --version` of the binary started here; unknown for a running server.
    pub version: Option<String>,
    /// The server started here; dropping it kills the process.
    _child: Option<tokio::process::Child>,
    /// The server's data dir: the temporary one of a server started here, else `--data-dir`
    /// (the soak reads the database's size there).
    pub data_dir: Option<PathBuf>,
}

impl Target {
    /// The server of `--serve` (started here) or of `--http`/`--grpc`/`--token`, refused
    /// unless both listeners are on loopback.
    pub async fn from_args(args: &Args) -> Result<Self, BoxError> {
        let target = match &args.serve {
            Some(bin) => Self::start(bin, args).await?,
            None => Self::running(args)?,
        };
        target.check_loopback()?;
        Ok(target)
    }

    /// A running server, named by its flags.
    fn running(args: &Args) -> Result<Self, BoxError> {
        Ok(Self {
            client: http_client()?,
            http: args
                .http
                .clone()
                .ok_or("give --serve BIN or --http/--grpc/--token")?,
            grpc: args.grpc.clone().ok_or("--grpc is required with --http")?,
            token: args
                .token
                .clone()
                .ok_or("--token is required with --http")?,
            pid: args.server_pid,
            version: None,
            _child: None,
            data_dir: args.data_dir.clone(),
        })
    }

    /// Starts `bin serve` on ports 0 with a temporary data dir whose quotas fit this
    /// invocation, and reads the bound addresses from the first line it prints.
    async fn start(bin: &Path, args: &Args) -> Result<Self, BoxError> {
        let data = data_dir(args)?;
        let mut cmd = tokio::process::Command::new(bin);
        cmd.arg("serve");
        // The working directory's `assets/` when it has one; otherwise `serve` finds its
        // bundled assets itself.
        let assets = std::env::current_dir()?.join("assets");
        if assets.is_dir() {
            cmd.arg("--assets-dir").arg(&assets);
        }
        let mut child = cmd
            .args([
                "--http",
                "127.0.0.1:0",
                "--grpc",
                "127.0.0.1:0",
                "--no-demo",
            ])
            .arg("--data-dir")
            .arg(&data)
            .arg("--config")
            .arg(data.join("loadgen.toml"))
            .env("RIGSTREAM_LOG", "warn")
            .stdout(std::process::Stdio::piped())
            .kill_on_drop(true)
            .spawn()
            .map_err(|e| format!("cannot start the server `{}`: {e}", bin.display()))?;
        let first = first_line(&mut child).await?;
        let v: serde_json::Value = serde_json::from_str(&first)?;
        let token = std::fs::read_to_string(data.join("admin-token"))?
            .trim()
            .to_owned();
        let version = match v["version"].as_str() {
            Some(version) => Some(version.to_owned()),
            None => binary_version(bin).await,
        };
        Ok(Self {
            client: http_client()?,
            http: v["http"].as_str().ok_or("no http")?.to_owned(),
            grpc: v["grpc"].as_str().ok_or("no grpc")?.to_owned(),
            token,
            pid: child.id(),
            version,
            _child: Some(child),
            data_dir: Some(data),
        })
    }

    /// Both listeners must be loopback `host:port`: the tool loads no one else's server.
    fn check_loopback(&self) -> Result<(), BoxError> {
        for (a, what) in [(&self.http, "http"), (&self.grpc, "grpc")] {
            let ip: std::net::SocketAddr = a
                .parse()
                .map_err(|_| format!("--{what} {a} is not host:port"))?;
            if !ip.ip().is_loopback() {
                return Err(
                    format!("--{what} {a}: rigstream-loadgen only loads loopback servers").into(),
                );
            }
        }
        Ok(())
    }

    /// `http://<http listener><path>`.
    fn url(&self, path: &str) -> String {
        format!("http://{}{path}", self.http)
    }

    /// `POST /v1/scenes` with this scenario text; the new scene's id.
    pub async fn create_scene(&self, scenario: &str) -> Result<String, BoxError> {
        let body = serde_json::json!({ "name": "loadgen", "scenario": scenario });
        let resp = self
            .client
            .post(self.url("/v1/scenes"))
            .bearer_auth(&self.token)
            .json(&body)
            .send()
            .await?;
        let status = resp.status().as_u16();
        let text = resp.text().await?;
        if status != 200 {
            return Err(format!("create scene: {status} {text}").into());
        }
        let scene: serde_json::Value = serde_json::from_str(&text)?;
        Ok(scene["id"].as_str().ok_or("no scene id")?.to_owned())
    }

    /// `GET /v1/scenes/<id>`: how many characters the scene has (0 when it does not say).
    pub async fn scene_characters(&self, scene: &str) -> Result<usize, BoxError> {
        let v: serde_json::Value = self
            .client
            .get(self.url(&format!("/v1/scenes/{scene}")))
            .bearer_auth(&self.token)
            .send()
            .await?
            .json()
            .await?;
        Ok(v["characterCount"].as_u64().unwrap_or(0) as usize)
    }

    /// `DELETE /v1/scenes/<id>`, best effort: a failed teardown does not fail the run.
    pub async fn delete_scene(&self, scene: &str) {
        let _ = self
            .client
            .delete(self.url(&format!("/v1/scenes/{scene}")))
            .bearer_auth(&self.token)
            .send()
            .await;
    }

    /// `POST <path>` with a JSON body and the token: the status and the answer's JSON (null
    /// when it is not JSON).
    pub async fn post_json(
        &self,
        path: &str,
        body: &serde_json::Value,
    ) -> Result<(u16, serde_json::Value), BoxError> {
        let resp = self
            .client
            .post(self.url(path))
            .bearer_auth(&self.token)
            .json(body)
            .send()
            .await?;
        answer(resp).await
    }

    /// `DELETE <path>` with the token: the status and the answer's JSON.
    pub async fn delete_json(&self, path: &str) -> Result<(u16, serde_json::Value), BoxError> {
        let resp = self
            .client
            .delete(self.url(path))
            .bearer_auth(&self.token)
            .send()
            .await?;
        answer(resp).await
    }

    /// `GET <path>` with the token: the status and the answer's JSON.
    pub async fn get_json(&self, path: &str) -> Result<(u16, serde_json::Value), BoxError> {
        let resp = self
            .client
            .get(self.url(path))
            .bearer_auth(&self.token)
            .send()
            .await?;
        answer(resp).await
    }

    /// `POST /v1/assets?name=<name>` with the file's bytes: the status and the `AssetInfo`.
    pub async fn upload(
        &self,
        name: &str,
        bytes: Vec<u8>,
    ) -> Result<(u16, serde_json::Value), BoxError> {
        let resp = self
            .client
            .post(self.url(&format!("/v1/assets?name={name}")))
            .bearer_auth(&self.token)
            .body(bytes)
            .send()
            .await?;
        answer(resp).await
    }

    /// `GET /metrics`: the server's Prometheus text.
    pub async fn metrics(&self) -> Result<String, BoxError> {
        Ok(self
            .client
            .get(self.url("/metrics"))
            .send()
            .await?
            .text()
            .await?)
    }
}

/// A JSON API answer: its status and body as JSON (null when the body is not JSON).
async fn answer(resp: reqwest::Response) -> Result<(u16, serde_json::Value), BoxError> {
    let status = resp.status().as_u16();
    let text = resp.text().await?;
    Ok((status, serde_json::from_str(&text).unwrap_or_default()))
}

/// The HTTP client of the JSON API and /metrics: plain HTTP/1.1 straight to the server (no
/// proxy from the environment; the server is on loopback).
fn http_client() -> Result<reqwest::Client, BoxError> {
    Ok(reqwest::Client::builder().no_proxy().build()?)
}

/// A fresh temporary data dir holding `loadgen.toml`: quotas above the largest scene and
/// the subscriber count of this invocation, and a control rate a sweep never meets.
fn data_dir(args: &Args) -> Result<PathBuf, BoxError> {
    let data = std::env::temp_dir().join(format!("rigstream-loadgen-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&data);
    std::fs::create_dir_all(&data)?;
    std::fs::write(
        data.join("loadgen.toml"),
        format!(
            "[limits]\ncharacters_per_tenant = {}\nsubscribers_per_tenant = {}\ncontrol_per_s = 10000\n",
            args.max_characters() + 1000,
            args.subscribers + 100
        ),
    )?;
    Ok(data)
}

/// The version `bin --version` prints (`rigstream 0.1.0` → `0.1.0`); `None` when it prints
/// none.
async fn binary_version(bin: &Path) -> Option<String> {
    let out = tokio::process::Command::new(bin)
        .arg("--version")
        .output()
        .await
        .ok()?;
    let text = String::from_utf8(out.stdout).ok()?;
    let version = text.split_whitespace().last()?;
    (out.status.success() && version.starts_with(|c: char| c.is_ascii_digit()))
        .then(|| version.to_owned())
}

/// The server's first stdout line (its addresses as JSON); the rest is read and dropped so
/// the pipe never fills.
async fn first_line(child: &mut tokio::process::Child) -> Result<String, BoxError> {
    let stdout = child.stdout.take().ok_or("no stdout")?;
    let mut lines = tokio::io::BufReader::new(stdout).lines();
    let first = lines
        .next_line()
        .await?
        .ok_or("the server printed nothing")?;
    tokio::spawn(async move { while let Ok(Some(_)) = lines.next_line().await {} });
    Ok(first)
}
