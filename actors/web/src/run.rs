//! Attaching to a job: `huge label --web --run runs/NAME` (the run directory through
//! `huge_runtime`), the run's numbers for the page, the bind rule.

use crate::transport::IpcTransport;
use crate::{Labeller, WebOptions};
use anyhow::{bail, Context, Result};
use huge_runtime::status::read_actor_status;
use huge_runtime::RunDir;
use std::net::SocketAddr;
use std::path::Path;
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
    /// Host names browsers may use besides the labeller's own addresses (`--allow-host`).
    pub allowed_hosts: Vec<String>,
}

impl Default for ServeOptions {
    fn default() -> Self {
        ServeOptions {
            bind: SocketAddr::from(([127, 0, 0, 1], 8080)),
            token: None,
            overlap: 1,
            answer_time: Duration::from_secs(30),
            allowed_hosts: Vec::new(),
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

/// The run's numbers shown on the page.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RunStats {
    /// Labels the selector trainer received (its status), else metrics.csv's last row.
    pub total_labels: Option<u64>,
    /// The last evaluation's success (metrics.csv's last row).
    pub success: Option<f64>,
}

/// Reads [`RunStats`] from `metrics.csv` and the selector trainer's status; missing files
/// give None.
pub fn read_run_stats(run_dir: &Path) -> RunStats {
    let run = RunDir::at(run_dir);
    let last = huge_report::read_metrics(&run_dir.join(huge_report::METRICS_FILE))
        .ok()
        .and_then(|rows| rows.last().copied());
    let selector = read_actor_status(&run, "selector").and_then(|s| s.selector().map(|s| s.labels));
    RunStats {
        total_labels: selector.or(last.map(|r| r.labels)),
        success: last.map(|r| r.eval_success as f64),
    }
}

/// `huge label --web --run DIR`: joins the run's queries and labels topics, serves the page,
/// prints its URL, and returns after Ctrl-C or the run's stop file.
pub fn serve(run_dir: &Path, options: ServeOptions) -> Result<()> {
    let run = RunDir::at(run_dir);
    let labeller = start(&run, options, None, crate::ATTACHED_STATUS_NAME.into())?;
    let description = labeller_description(&run)?;
    eprintln!("web labeller attached to {}", run_dir.display());
    eprintln!("task: {description}");
    eprintln!("labels are stored in {}", run.labels_db().display());
    println!("{}", labeller.url(None));
    eprintln!("open it with ?annotator=NAME added (or type a name on the page); Ctrl-C stops");
    // The operator key is this process's (random, never written to disk): it opens every
    // answer and lets its holder answer as anyone, so it goes to the operator's terminal only.
    eprintln!(
        "the labels so far, for you only (the key is new for each start of the labeller): {} \
         or {}",
        labeller.export_url(crate::ExportFormat::Csv),
        labeller.export_url(crate::ExportFormat::Json)
    );
    labeller.join()?;
    eprintln!("web labeller detached");
    Ok(())
}

/// The web labeller a supervisor starts (`pipeline.labels = "web"`, `huge actor web`): the
/// settings of `pipeline.web`, the token from `HUGE_LABEL_TOKEN`, the operator key from the
/// supervisor (`operator_key`, the same across restarts; the supervisor shows it, this
/// process's log does not). Its status file is `status/<name>.json`; it stops with the run.
pub fn serve_supervised(run_dir: &Path, name: &str, operator_key: String) -> Result<()> {
    let run = RunDir::at(run_dir);
    let config = run.read_config(&[])?;
    let web = &config.pipeline.web;
    let options = ServeOptions {
        bind: web.bind,
        token: std::env::var("HUGE_LABEL_TOKEN").ok(),
        overlap: web.overlap,
        answer_time: Duration::from_secs_f64(web.answer_s),
        allowed_hosts: web.allow_hosts.clone(),
    };
    let labeller = start(&run, options, Some(operator_key), name.to_owned())?;
    tracing::info!(addr = %labeller.addr(), "serving the labelling page");
    labeller.join()
}

fn labeller_description(run: &RunDir) -> Result<&'static str> {
    Ok(run.read_config(&[])?.env.build().spec().description)
}

/// Checks the options, joins the run's topics and starts serving; Ctrl-C (and SIGTERM)
/// stop it.
fn start(
    run: &RunDir,
    options: ServeOptions,
    operator_key: Option<String>,
    status_name: String,
) -> Result<Labeller> {
    check_bind(options.bind, options.token.as_deref())?;
    if options.overlap == 0 {
        bail!("--overlap must be at least 1");
    }
    if !(options.answer_time.as_secs_f64() >= 1.0) {
        bail!("--answer-s must be at least 1 second");
    }
    let config = run.read_config(&[])?;
    let id = run.run_id()?;
    let env = config.env.build();
    let mut web = WebOptions::new(run.labels_db());
    web.bind = options.bind;
    web.token = options.token;
    web.operator_key = operator_key;
    web.overlap = options.overlap;
    web.answer_time = options.answer_time;
    web.allowed_hosts = options.allowed_hosts;
    web.query_expiry = Some(Duration::from_secs_f64(config.pipeline.query_timeout_s));
    web.run_dir = Some(run.path.clone());
    web.heartbeat = Duration::from_secs_f64(config.pipeline.heartbeat_s.max(0.05));
    web.run_id = id.as_str().to_owned();
    web.status_name = status_name;
    let transport = IpcTransport::factory(id, web.status_name.clone());
    let labeller = Labeller::start(web, env, transport)?;
    let stopper = labeller.stopper();
    ctrlc::set_handler(move || stopper.stop()).context("installing the Ctrl-C handler")?;
    Ok(labeller)
}
