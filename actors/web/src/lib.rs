//! The web labeller: people answer "which of these two states is closer to the goal?" from a
//! browser (a computer or a phone), several at once, while a job trains.
//!
//! ```text
//!  selector trainer --queries--> [transport thread] --Incoming--> [HTTP side: pool + SQLite]
//!                                 (iceoryx2 ports)                   |  GET /api/next, POST /api/answer
//!  selector trainer <--labels--- [transport thread] <--Label-------- +  (after the commit)
//! ```
//!
//! - `huge label --web --run runs/NAME` ([`serve`]) joins the run and serves the page on
//!   127.0.0.1:8080 (`--bind`); any address but loopback needs `--token`. It prints the
//!   page's URL on stdout and the export's, with the operator key, on stderr.
//! - Each question goes to one annotator at a time (or `overlap` of them), for 30 s of answer
//!   time plus a margin ([`pool`]); a lease that runs out is stored as `timed_out` and the
//!   question returns to the pool.
//! - Every answer is committed to `runs/NAME/labels.sqlite` (WAL, `synchronous = FULL`)
//!   before it is acknowledged and before it is published ([`store`]); only the first answer
//!   per question is published.
//! - The message side is a [`Transport`] on its own thread (iceoryx2 ports are not `Send`):
//!   [`IpcTransport`] in a run, [`MemoryTransport`] in tests.
//!
//! HTTP interface (JSON unless said otherwise; with a token, every request carries it as
//! `?token=`, an `X-Huge-Token` header or `Authorization: Bearer`, else 401; every request
//! meets the [security rules](#security-rules) first):
//!
//! | request | must carry | answer |
//! |---|---|---|
//! | `GET /` | | the page (`/?annotator=alice`) |
//! | `GET /api/next?annotator=NAME` | the name's cookie once it has one | `{query_id, lease_s, goal_png, left_png, right_png, description, annotator_count, total_labels, success}`; `query_id` null when nothing waits; the first visit as a free name sets its cookie |
//! | `POST /api/answer` `{query_id, annotator, answer}` | `Content-Type: application/json`, the name's cookie | `{stored: true, published, query_id, answer, annotator, annotator_count, total_labels, success}` (nothing about the oracle); `answer` is `left`, `right`, `dont_know` (or `timed_out`: the page's countdown ran out) |
//! | `GET /api/image/{query_id}/{left,right,goal}.png` | | the 64x64 render, scaled up (nearest neighbour) |
//! | `GET /api/status` | | pool, counters, annotators, the run's labels and success |
//! | `GET /export.csv`, `GET /export.json` | the operator key | every stored row ([`export`]) |
//!
//! The operator key (`?key=` or `X-Huge-Operator-Key`) also stands in for any annotator's
//! cookie (a researcher's script may answer as anyone).
//!
//! # Security rules
//!
//! The labeller runs on a researcher's machine, usually on 127.0.0.1, while they browse the
//! web; people's answers train the robot and are the data of a study. So other sites' pages,
//! other local users and other annotators must not be able to answer, to read the answers, or
//! to answer under someone else's name. Every rule below is checked before anything is stored
//! or published, and every refusal is a 4xx with `{"error": "..."}` that says what was wrong
//! (the connection-level cuts, a head that never ends or a malformed one, are hyper's).
//!
//! - **Host allow-list** (421): a request must name, in `Host` (and in an absolute URI), the
//!   bound `ip:port`, `localhost:PORT`, `127.0.0.1:PORT`, `[::1]:PORT`, the very address the
//!   client connected to (a labeller on 0.0.0.0 reached by one of the machine's addresses),
//!   or a name in [`WebOptions::allowed_hosts`] (`--allow-host`, e.g. a public name behind a
//!   proxy). A DNS-rebinding page reaches 127.0.0.1 under its own name, and its browser then
//!   treats the labeller as its own origin: only the Host shows it.
//! - **Origin** (403): a request with an `Origin` that is not `http://` or `https://` and an
//!   allowed host is refused, whatever its method; so is any request but the page itself
//!   (`/`, `/index.html`, which a link may open) that the browser marks `Sec-Fetch-Site:
//!   cross-site` or `same-site` (another port of localhost is same-site). Browsers send
//!   `Origin` with every POST, so a request without one is not a page's: a script (curl,
//!   `huge annotate`). It is allowed only with the annotator's cookie or the operator key,
//!   which `POST /api/answer` needs anyway (below). The access token is not enough: it is in
//!   the URL every annotator is given, so it tells nothing about who sends.
//! - **JSON only** (415): `POST /api/answer` needs `Content-Type: application/json` (with any
//!   parameters). A cross-site form can only send form or text bodies, and a cross-site fetch
//!   of JSON needs a CORS preflight, which this server never grants.
//! - **The export needs the operator key** (403), with or without a token: 128 random bits
//!   drawn when the labeller starts, printed by `huge label --web` on its terminal
//!   ([`Labeller::export_url`]), kept in memory only. Without it, on loopback without a token
//!   any process of any local user could read every answer; with a token, every annotator
//!   could (and see the oracle's verdicts and the others' answers, which biases a study). It
//!   is not stored in the run directory: whoever can read that directory can read
//!   `labels.sqlite` itself, and a file would be one more secret left behind after the run; a
//!   restarted labeller prints a new one.
//! - **An annotator name belongs to one browser** (403): the first `GET /api/next` as a free
//!   name answers with a cookie `huge_annotator_PORT` (128 random bits; `HttpOnly`,
//!   `SameSite=Strict`, `Path=/`; named per port because browsers share cookies across the
//!   ports of a host); later visits and answers under that name need it, and a browser that
//!   changes its name gets a new cookie for the new one (a cookie planted by another site
//!   never binds a name). Only the operator key acts as anyone. The bindings live in memory:
//!   a restarted labeller binds each name again to the first browser that uses it.
//! - **Bounded resources**: at most [`WebOptions::max_connections`] (64) connections at once
//!   (more wait unaccepted); a request head, and a kept-alive connection's next one, within
//!   [`WebOptions::header_timeout`] (5 s), else the connection is cut (a client that holds it
//!   without sending); a body within [`WebOptions::request_timeout`] (10 s, else 408) and at
//!   most [`MAX_BODY_BYTES`] (16 KiB, else 413); a response the client stops reading for that
//!   long cuts the connection; at most [`WebOptions::max_annotators`] (1000) names, of 1 to 64
//!   characters, so that the per-annotator state stays bounded.
//! - **No framing, sniffing, Referer or caching**: every response says `X-Frame-Options:
//!   DENY` and `Content-Security-Policy: frame-ancestors 'none'` (another site cannot frame
//!   the page and have people click through it), `X-Content-Type-Options: nosniff`,
//!   `Referrer-Policy: no-referrer` (the URL may hold the token) and `Cache-Control:
//!   no-store`.
//! - **No oracle in replies**: the answer's reply says nothing about whether the simulated
//!   oracle agrees (telling people would bias a human study); `oracle_agrees` stays in the
//!   database for the researcher.
//!
//! Bad requests (unknown or expired question, a second answer, malformed JSON) get a 4xx
//! with `{"error": "..."}` and change nothing.

mod conn;
mod guard;
mod http;
pub mod pool;
mod run;
pub mod scripted;
pub mod transport;

/// The durable label store (its own crate: the goal-selector trainer reads it back).
pub use guard::check_host_name;
pub use huge_labels as store;
pub use huge_labels::{export, ExportFormat, LabelRecord, Store, StoredLabel, DB_FILE};
pub use run::{check_bind, read_run_stats, serve, serve_supervised, RunStats, ServeOptions};

/// The status file's name of a web labeller attached by hand (`huge label --web`).
pub const ATTACHED_STATUS_NAME: &str = "labeller-web";
pub use transport::{
    IpcTransport, MemoryHandle, MemoryTransport, Renderer, Transport, TransportFactory,
};

use anyhow::{Context, Result};
use huge_envs::Env;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

/// Largest request body accepted (bytes); a larger one gets 413.
pub const MAX_BODY_BYTES: usize = 16 * 1024;

/// How a web labeller runs.
#[derive(Clone, Debug)]
pub struct WebOptions {
    /// Address to listen on; port 0 picks a free one ([`Labeller::addr`] tells which).
    pub bind: SocketAddr,
    /// Access token every request must carry; required on any address but loopback.
    pub token: Option<String>,
    /// The operator key: it opens the export and lets a request answer as any annotator.
    /// None: 128 random bits, new for each labeller process ([`Labeller::operator_key`]).
    pub operator_key: Option<String>,
    /// Host names a request may name besides the labeller's own addresses (`--allow-host`):
    /// a public name behind a proxy. `NAME` allows `NAME` and `NAME:PORT` (the bound port),
    /// `NAME:PORT` exactly that.
    pub allowed_hosts: Vec<String>,
    /// Most annotator names one labeller binds to browsers (cookies); a new name beyond it is
    /// refused, so that nobody can grow the labeller's memory without bound.
    pub max_annotators: usize,
    /// Connections served at once; more wait (in the kernel's queue) until one closes.
    pub max_connections: usize,
    /// A request head (and, on a kept-alive connection, the next one) must arrive within
    /// this; else the connection is closed (a client that holds it without sending).
    pub header_timeout: Duration,
    /// A request body must arrive within this (else 408), and a response that the client
    /// stops reading for this long cuts the connection.
    pub request_timeout: Duration,
    /// Annotators per question (1: each question to one annotator; more: agreement).
    pub overlap: usize,
    /// Answer time an annotator gets (the countdown): 30 s.
    pub answer_time: Duration,
    /// Extra time before a lease ends (network, a slow tap): an answer within
    /// `answer_time + lease_margin` is accepted.
    pub lease_margin: Duration,
    /// A question nobody holds leaves the pool this long after it arrived (the selector
    /// trainer's `pipeline.query_timeout_s`); None keeps it until answered.
    pub query_expiry: Option<Duration>,
    /// The SQLite database (runs/NAME/labels.sqlite).
    pub db_path: PathBuf,
    /// The run directory: the run's labels and success are read from it, its `control/stop`
    /// stops the labeller, and the heartbeat goes to `status/<status_name>.json`.
    pub run_dir: Option<PathBuf>,
    pub status_name: String,
    pub heartbeat: Duration,
    /// Pixels per render pixel of the PNGs.
    pub png_scale: u32,
    /// Compute the oracle's distances and store whether each answer agrees (simulation).
    pub oracle: bool,
    /// Stored with every row (query ids restart when a selector trainer restarts).
    pub run_id: String,
    /// Longest wait of the transport thread for queries before it looks for labels to send.
    pub transport_poll: Duration,
}

impl WebOptions {
    /// The defaults: 127.0.0.1:8080, no token, overlap 1, 30 s + 5 s leases, scale 4.
    pub fn new(db_path: PathBuf) -> WebOptions {
        WebOptions {
            bind: SocketAddr::from(([127, 0, 0, 1], 8080)),
            token: None,
            allowed_hosts: Vec::new(),
            operator_key: None,
            max_annotators: 1000,
            max_connections: 64,
            header_timeout: Duration::from_secs(5),
            request_timeout: Duration::from_secs(10),
            overlap: 1,
            answer_time: Duration::from_secs(30),
            lease_margin: Duration::from_secs(5),
            query_expiry: None,
            db_path,
            run_dir: None,
            status_name: ATTACHED_STATUS_NAME.into(),
            heartbeat: Duration::from_millis(500),
            png_scale: 4,
            oracle: true,
            run_id: String::new(),
            transport_poll: Duration::from_millis(50),
        }
    }
}

/// Asks a running labeller to stop; cheap to clone (a Ctrl-C handler keeps one).
#[derive(Clone, Debug)]
pub struct Stopper(Arc<tokio::sync::watch::Sender<bool>>);

impl Stopper {
    pub fn stop(&self) {
        self.0.send_replace(true);
    }

    pub fn is_stopped(&self) -> bool {
        *self.0.borrow()
    }
}

/// A running web labeller: an HTTP server (tokio) and a transport thread.
pub struct Labeller {
    addr: SocketAddr,
    token: Option<String>,
    operator_key: String,
    stopper: Stopper,
    thread: Option<JoinHandle<Result<()>>>,
}

/// The labelling page of a labeller on `addr`, for `annotator`, with the token if one is set.
pub fn page_url(addr: SocketAddr, annotator: Option<&str>, token: Option<&str>) -> String {
    let mut params = Vec::new();
    if let Some(a) = annotator {
        params.push(format!("annotator={}", http::url_encode(a)));
    }
    if let Some(t) = token {
        params.push(format!("token={t}"));
    }
    let query = if params.is_empty() {
        String::new()
    } else {
        format!("?{}", params.join("&"))
    };
    format!("http://{addr}/{query}")
}

/// The export of a labeller on `addr`, opened by its operator key (and the token, if any).
pub fn export_url(
    addr: SocketAddr,
    format: ExportFormat,
    operator_key: &str,
    token: Option<&str>,
) -> String {
    let file = match format {
        ExportFormat::Csv => "export.csv",
        ExportFormat::Json => "export.json",
    };
    let token = token.map_or(String::new(), |t| format!("&token={t}"));
    format!("http://{addr}/{file}?key={operator_key}{token}")
}

impl Labeller {
    /// Checks the options, opens the database, binds the address and starts serving;
    /// returns once requests are accepted.
    pub fn start(
        mut options: WebOptions,
        env: Box<dyn Env>,
        transport: TransportFactory,
    ) -> Result<Labeller> {
        check_bind(options.bind, options.token.as_deref())?;
        for name in &options.allowed_hosts {
            check_host_name(name)?;
        }
        let store = Store::open(&options.db_path)?;
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .max_blocking_threads(8)
            .thread_name("web-http")
            .enable_all()
            .build()
            .context("starting the HTTP runtime")?;
        let listener = runtime
            .block_on(tokio::net::TcpListener::bind(options.bind))
            .with_context(|| format!("listening on {}", options.bind))?;
        let addr = listener.local_addr()?;
        let (stop_tx, _) = tokio::sync::watch::channel(false);
        let stopper = Stopper(Arc::new(stop_tx));
        let token = options.token.clone();
        let operator_key = match &options.operator_key {
            Some(k) => guard::check_key(k)?,
            None => huge_runtime::random_key(),
        };
        options.operator_key = Some(operator_key.clone());
        let server = http::Server::new(options, env, store, transport, stopper.clone(), addr)?;
        let thread = std::thread::Builder::new()
            .name("web-labeller".into())
            .spawn(move || server.run(runtime, listener))
            .context("starting the labeller thread")?;
        Ok(Labeller {
            addr,
            token,
            operator_key,
            stopper,
            thread: Some(thread),
        })
    }

    /// The address it listens on (the real port when `bind` asked for port 0).
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// The page's address for `annotator` (with the token, if any).
    pub fn url(&self, annotator: Option<&str>) -> String {
        page_url(self.addr, annotator, self.token.as_deref())
    }

    /// The operator key (see [`WebOptions::operator_key`]).
    pub fn operator_key(&self) -> &str {
        &self.operator_key
    }

    /// The export's address, with the operator key (and the token, if any).
    pub fn export_url(&self, format: ExportFormat) -> String {
        export_url(self.addr, format, &self.operator_key, self.token.as_deref())
    }

    pub fn stopper(&self) -> Stopper {
        self.stopper.clone()
    }

    /// Asks it to stop: the server finishes the requests in flight, the labels already
    /// stored are published, the last heartbeat is written.
    pub fn stop(&self) {
        self.stopper.stop();
    }

    /// Waits until it stopped (after [`Labeller::stop`], its stop file, or a transport
    /// error, which is returned).
    pub fn join(mut self) -> Result<()> {
        match self.thread.take().map(|t| t.join()) {
            Some(Ok(result)) => result,
            Some(Err(_)) => anyhow::bail!("the web labeller thread panicked"),
            None => Ok(()),
        }
    }
}

impl Drop for Labeller {
    fn drop(&mut self) {
        if let Some(thread) = self.thread.take() {
            self.stopper.stop();
            let _ = thread.join();
        }
    }
}
