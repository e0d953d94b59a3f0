//! A scripted annotator: it answers a web labeller's questions by the oracle, through the same
//! HTTP interface a person's browser uses (`GET /api/next`, `POST /api/answer`). It tests the
//! web path end to end and counts how many labels a run takes when every one comes through it.
//!
//! Like a browser it keeps the annotator cookie its first `GET /api/next` is given and sends it
//! back with every request (the labeller refuses answers under a name without it), sends
//! its answers as `application/json`, and sends no Origin (it is no page of another site).

use anyhow::{bail, Context, Result};
use serde_json::{json, Value};
use std::path::Path;
use std::time::{Duration, Instant};

/// What `huge annotate` was asked.
#[derive(Clone, Debug)]
pub struct ScriptedOptions {
    /// The labeller's address, as `huge label --web` printed it (a path or query is ignored).
    pub url: String,
    pub token: Option<String>,
    pub annotator: String,
    /// Stop after this many answers.
    pub max_labels: Option<u64>,
}

/// The answers given.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ScriptedCounts {
    pub left: u64,
    pub right: u64,
    pub dont_know: u64,
    /// Answers the labeller refused (a 4xx: the lease ran out, the question expired).
    pub refused: u64,
    /// Answers that found no labeller to take them (it went away between question and answer).
    pub unsent: u64,
}

impl ScriptedCounts {
    pub fn answers(&self) -> u64 {
        self.left + self.right + self.dont_know
    }
}

/// `http://host:port` of a URL such as `http://127.0.0.1:8080/?token=x`.
fn base_url(url: &str) -> Result<String> {
    let rest = url
        .strip_prefix("http://")
        .with_context(|| format!("--url {url}: expected http://HOST:PORT/"))?;
    let host = rest.split(['/', '?']).next().unwrap_or("");
    if host.is_empty() {
        bail!("--url {url}: no host");
    }
    Ok(format!("http://{host}"))
}

/// The `name=value` of an annotator cookie the labeller sets in `headers`, if any.
fn annotator_cookie(headers: &ureq::http::HeaderMap) -> Option<String> {
    headers
        .get_all("set-cookie")
        .iter()
        .filter_map(|v| v.to_str().ok())
        .filter_map(|v| v.split(';').next())
        .map(str::trim)
        .find(|pair| pair.starts_with("huge_annotator_"))
        .map(str::to_owned)
}

/// How long to wait before asking again when no question waits.
const IDLE_WAIT: Duration = Duration::from_millis(200);
/// Give up after the labeller has been unreachable this long.
const UNREACHABLE_FOR: Duration = Duration::from_secs(10);

/// Answers by the oracle until the run stops (`control/stop`), the labeller goes away, or
/// `max_labels` answers were given.
pub fn annotate(run_dir: &Path, options: &ScriptedOptions) -> Result<ScriptedCounts> {
    let run = huge_runtime::RunDir::at(run_dir);
    let config = run.read_config(&[])?;
    run.run_id()?; // a multi-process run, or a clear error
    let env = config.env.build();
    let base = base_url(&options.url)?;
    let agent: ureq::Agent = ureq::Agent::config_builder()
        .http_status_as_error(false)
        .timeout_global(Some(Duration::from_secs(10)))
        .build()
        .into();
    let stop_file = run.stop_file();
    let mut counts = ScriptedCounts::default();
    let mut last_contact = Instant::now();
    // The annotator cookie (`huge_annotator_PORT=...`), once the labeller gave one.
    let mut cookie: Option<String> = None;
    let next_url = format!(
        "{base}/api/next?annotator={}",
        crate::http::url_encode(&options.annotator)
    );
    loop {
        if stop_file.exists() || options.max_labels.is_some_and(|m| counts.answers() >= m) {
            return Ok(counts);
        }
        let mut request = agent.get(&next_url);
        if let Some(t) = &options.token {
            request = request.header("X-Huge-Token", t);
        }
        if let Some(c) = &cookie {
            request = request.header("Cookie", c);
        }
        let mut response = match request.call() {
            Ok(r) => r,
            Err(e) => {
                if last_contact.elapsed() > UNREACHABLE_FOR {
                    if stop_file.exists() {
                        return Ok(counts);
                    }
                    bail!("the labeller at {base} is unreachable: {e}");
                }
                std::thread::sleep(IDLE_WAIT);
                continue;
            }
        };
        last_contact = Instant::now();
        if let Some(c) = annotator_cookie(response.headers()) {
            cookie = Some(c);
        }
        let status = response.status().as_u16();
        let body: Value = response
            .body_mut()
            .read_json()
            .with_context(|| format!("GET /api/next answered {status} without JSON"))?;
        if status != 200 {
            bail!("GET /api/next: {status}: {}", body["error"]);
        }
        let Some(query_id) = body["query_id"].as_u64() else {
            std::thread::sleep(IDLE_WAIT);
            continue;
        };
        let floats = |key: &str| -> Result<Vec<f32>> {
            serde_json::from_value(body[key].clone())
                .with_context(|| format!("GET /api/next: `{key}` is not a list of numbers"))
        };
        let (goal, left, right) = (
            floats("goal")?,
            floats("left_state")?,
            floats("right_state")?,
        );
        let (dl, dr) = (
            env.oracle_distance(&left, &goal),
            env.oracle_distance(&right, &goal),
        );
        let answer = if dl < dr {
            "left"
        } else if dr < dl {
            "right"
        } else {
            "dont_know"
        };
        let body = json!({"query_id": query_id, "annotator": options.annotator, "answer": answer});
        let post = || {
            let mut request = agent.post(&format!("{base}/api/answer"));
            if let Some(t) = &options.token {
                request = request.header("X-Huge-Token", t);
            }
            if let Some(c) = &cookie {
                request = request.header("Cookie", c);
            }
            request.send_json(&body)
        };
        // The labeller closes connections idle for a few seconds; one that closed just as the
        // answer went out is tried once more (a second answer, if the first was stored, is
        // refused, not stored twice). A labeller gone between question and answer (killed,
        // restarting) loses this answer; asking again waits for it, or gives up after
        // `UNREACHABLE_FOR`.
        let Ok(response) = post().or_else(|_| post()) else {
            counts.unsent += 1;
            std::thread::sleep(IDLE_WAIT);
            continue;
        };
        last_contact = Instant::now();
        match response.status().as_u16() {
            200 => match answer {
                "left" => counts.left += 1,
                "right" => counts.right += 1,
                _ => counts.dont_know += 1,
            },
            400..=499 => counts.refused += 1,
            other => bail!("POST /api/answer: the labeller answered {other}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_base_url_drops_the_path_and_the_query() {
        assert_eq!(
            base_url("http://127.0.0.1:8080/?token=abc").unwrap(),
            "http://127.0.0.1:8080"
        );
        assert_eq!(base_url("http://[::1]:80").unwrap(), "http://[::1]:80");
        assert!(base_url("https://example.org/").is_err());
        assert!(base_url("http:///").is_err());
    }
}
