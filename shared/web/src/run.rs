//! Attaching to a job: `huge label --web --run runs/NAME`, the run directory's files
//! (config, run id, metrics, status, stop), the bind rule.

use crate::transport::IpcTransport;
use crate::{Labeller, WebOptions, DB_FILE};
use anyhow::{bail, Context, Result};
use huge_config::RunConfig;
use huge_ipc::RunId;
use serde_json::{json, Value};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// What `huge label --web` was asked.
#[derive(Clone, Debug)]
pub struct ServeOptions {
    pub bind: SocketAddr,
    pub token: Option<String>,
    /// Annotators per question (`--overlap N`).
    pub overlap: usize,
    /// The countdown of each question (`--answer-s`, the paper's 30 s).
    pub answer_time: Duration,
}

impl Default for ServeOptions {
    fn default() -> Self {
        ServeOptions {
            bind: SocketAddr::from(([127, 0, 0, 1], 8080)),
            token: None,
            overlap: 1,
            answer_time: Duration::from_secs(30),
        }
    }
}

/// Refuses any address but loopback without a token, and tokens that do not fit in a URL.
pub fn check_bind(bind: SocketAddr, token: Option<&str>) -> Result<()> {
    if let Some(t) = token {
        let ok = !t.is_empty()
            && t.bytes()
                .all(|b| b.is_ascii_alphanumeric() || b"-_.~".contains(&b));
        if !ok {
            bail!("the access token must be letters, digits or - _ . ~ (it travels in URLs)");
        }
    }
    if !bind.ip().is_loopback() && token.is_none() {
        bail!(
            "refusing to serve the labeller on {bind} without an access token: on any address \
             but loopback anyone who can reach it could answer; pass --token TOKEN (and give \
             annotators the URL with ?token=TOKEN), or bind 127.0.0.1"
        );
    }
    Ok(())
}

/// The run's iceoryx2 namespace, from `control/run_id`.
pub fn run_id(run_dir: &Path) -> Result<RunId> {
    let path = run_dir.join("control").join("run_id");
    let text = std::fs::read_to_string(&path).with_context(|| {
        format!(
            "reading {}: is {} a multi-process run directory (huge run without --lockstep)?",
            path.display(),
            run_dir.display()
        )
    })?;
    Ok(RunId::new(text.trim())?)
}

pub(crate) fn now_unix() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

/// The run's numbers shown on the page.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RunStats {
    /// Labels the selector trainer received (its status file), else metrics.csv's last row.
    pub total_labels: Option<u64>,
    /// The last evaluation's success (metrics.csv's last row).
    pub success: Option<f64>,
}

/// Reads [`RunStats`] from `metrics.csv` and `status/selector.json`; missing files give None.
pub fn read_run_stats(run_dir: &Path) -> RunStats {
    let mut stats = RunStats::default();
    if let Ok(text) = std::fs::read_to_string(run_dir.join("metrics.csv")) {
        let mut lines = text.lines().filter(|l| !l.trim().is_empty());
        if let Some(header) = lines.next() {
            let columns: Vec<&str> = header.split(',').map(str::trim).collect();
            if let Some(last) = lines.last() {
                let fields: Vec<&str> = last.split(',').map(str::trim).collect();
                let field = |name: &str| {
                    columns
                        .iter()
                        .position(|c| *c == name)
                        .and_then(|i| fields.get(i))
                        .copied()
                };
                stats.success = field("eval_success").and_then(|v| v.parse().ok());
                stats.total_labels = field("labels").and_then(|v| v.parse().ok());
            }
        }
    }
    let selector = run_dir.join("status").join("selector.json");
    if let Ok(bytes) = std::fs::read(selector) {
        if let Ok(v) = serde_json::from_slice::<Value>(&bytes) {
            if let Some(n) = v["counters"]["labels"].as_u64() {
                stats.total_labels = Some(n);
            }
        }
    }
    stats
}

/// True when the run's supervisor (the pid in `status/supervisor.json`) no longer exists: a
/// crashed or killed job, whose stop file will never come. Unknown (no status yet) is not gone.
pub(crate) fn supervisor_gone(run_dir: &Path) -> bool {
    let Ok(bytes) = std::fs::read(run_dir.join("status").join("supervisor.json")) else {
        return false;
    };
    let Some(pid) = serde_json::from_slice::<Value>(&bytes)
        .ok()
        .and_then(|v| v["pid"].as_u64())
    else {
        return false;
    };
    u32::try_from(pid).is_ok_and(|pid| !huge_ipc::process_alive(pid))
}

/// Writes `status/<name>.json` in the shape every actor's heartbeat has (see
/// huge-supervisor's `ActorStatus`), through a temporary file and a rename.
pub(crate) fn write_status(
    run_dir: &Path,
    name: &str,
    started_unix: f64,
    counters: Value,
    values: Value,
) -> Result<()> {
    let dir = run_dir.join("status");
    std::fs::create_dir_all(&dir)?;
    let status = json!({
        "name": name,
        "role": "labeller",
        "pid": std::process::id(),
        "heartbeat_unix": now_unix(),
        "started_unix": started_unix,
        "counters": counters,
        "values": values,
    });
    let tmp = dir.join(format!(".{name}.json.tmp"));
    std::fs::write(&tmp, serde_json::to_vec_pretty(&status)?)?;
    std::fs::rename(&tmp, dir.join(format!("{name}.json")))?;
    Ok(())
}

/// `huge label --web --run DIR`: joins the run's queries and labels topics, serves the page,
/// prints its URL, and returns after Ctrl-C or the run's stop file.
pub fn serve(run_dir: &Path, options: ServeOptions) -> Result<()> {
    check_bind(options.bind, options.token.as_deref())?;
    if options.overlap == 0 {
        bail!("--overlap must be at least 1");
    }
    if !(options.answer_time.as_secs_f64() >= 1.0) {
        bail!("--answer-s must be at least 1 second");
    }
    let config = RunConfig::load(&run_dir.join("config.toml"), &[])?;
    let id = run_id(run_dir)?;
    let env = config.env.build();
    let description = env.spec().description;
    let mut web = WebOptions::new(run_dir.join(DB_FILE));
    web.bind = options.bind;
    web.token = options.token;
    web.overlap = options.overlap;
    web.answer_time = options.answer_time;
    web.query_expiry = Some(Duration::from_secs_f64(config.pipeline.query_timeout_s));
    web.run_dir = Some(PathBuf::from(run_dir));
    web.heartbeat = Duration::from_secs_f64(config.pipeline.heartbeat_s.max(0.05));
    web.run_id = id.as_str().to_owned();
    let transport = IpcTransport::factory(id, web.status_name.clone());
    let labeller = Labeller::start(web, env, transport)?;
    let stopper = labeller.stopper();
    ctrlc::set_handler(move || stopper.stop()).context("installing the Ctrl-C handler")?;
    eprintln!("web labeller attached to {}", run_dir.display());
    eprintln!("task: {description}");
    eprintln!("labels are stored in {}", run_dir.join(DB_FILE).display());
    println!("{}", labeller.url(None));
    eprintln!("open it with ?annotator=NAME added (or type a name on the page); Ctrl-C stops");
    labeller.join()?;
    eprintln!("web labeller detached");
    Ok(())
}
