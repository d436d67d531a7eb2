//! A sim as an Agones GameServer: when Agones runs it (it sets `AGONES_SDK_HTTP_PORT`), the
//! sim talks to the SDK sidecar's REST gateway on localhost: `Ready` once it serves,
//! `Health` pings every [`HEALTH_EVERY`], the `scenes` counter set to the scenes it runs, and
//! `Allocate` while it runs any (an allocated GameServer is not removed when the Fleet scales
//! down; `Ready` again once it runs none), so the Fleet's autoscaler sees its load. Nothing here changes what
//! the sim does; a sidecar that is down is retried and logged.

use std::sync::Arc;
use std::time::Duration;

use rigstream_service::app::App;

/// How often the sim tells Agones it is healthy (the Fleet's `health.periodSeconds` is 5).
pub const HEALTH_EVERY: Duration = Duration::from_secs(2);

/// The counter the sim keeps at its running scene count.
pub const SCENES_COUNTER: &str = "scenes";

/// The SDK gateway's address when Agones runs this process.
pub fn sdk_from_env() -> Option<String> {
    let port: u16 = std::env::var("AGONES_SDK_HTTP_PORT").ok()?.parse().ok()?;
    Some(format!("http://127.0.0.1:{port}"))
}

/// Marks the GameServer ready, then pings health and keeps the counter, until the process
/// ends.
pub async fn run(sdk: String, app: Arc<App>) {
    let http = match reqwest::Client::builder()
        .no_proxy()
        .timeout(Duration::from_secs(2))
        .build()
    {
        Ok(c) => c,
        Err(e) => {
            tracing::error!("agones: no HTTP client: {e}");
            return;
        }
    };
    // The sidecar may start after the sim: Ready is retried until it is taken.
    loop {
        match post(&http, &format!("{sdk}/ready"), serde_json::json!({})).await {
            Ok(()) => break,
            Err(e) => tracing::warn!("agones: Ready not taken yet ({e}); retrying"),
        }
        tokio::time::sleep(Duration::from_millis(500)).await;
    }
    tracing::info!("agones: the GameServer is Ready");
    let mut every = tokio::time::interval(HEALTH_EVERY);
    let mut last = None;
    // Whether the GameServer is Allocated (it runs scenes) or Ready, as last told.
    let mut allocated = Some(false);
    loop {
        every.tick().await;
        if let Err(e) = post(&http, &format!("{sdk}/health"), serde_json::json!({})).await {
            tracing::warn!("agones: health ping failed: {e}");
        }
        let scenes = app.scene_handles().len() as i64;
        let busy = scenes > 0;
        if allocated != Some(busy) {
            let state = if busy { "allocate" } else { "ready" };
            match post(&http, &format!("{sdk}/{state}"), serde_json::json!({})).await {
                Ok(()) => allocated = Some(busy),
                Err(e) => tracing::warn!("agones: {state} failed: {e}"),
            }
        }
        if last != Some(scenes) {
            let url = format!("{sdk}/v1beta1/counters/{SCENES_COUNTER}");
            match http
                .patch(url)
                .json(&serde_json::json!({ "count": scenes }))
                .send()
                .await
            {
                Ok(r) if r.status().is_success() => last = Some(scenes),
                Ok(r) => tracing::warn!("agones: counter update answered {}", r.status()),
                Err(e) => tracing::warn!("agones: counter update failed: {e}"),
            }
        }
    }
}

async fn post(http: &reqwest::Client, url: &str, body: serde_json::Value) -> Result<(), String> {
    let r = http
        .post(url)
        .json(&body)
        .send()
        .await
        .map_err(|e| e.to_string())?;
    if r.status().is_success() {
        Ok(())
    } else {
        Err(format!("{url} answered {}", r.status()))
    }
}
