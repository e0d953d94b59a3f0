//! The HTTP side: axum routes, the token check, the pool and the store behind one lock.

use crate::conn::{self, Limits};
use crate::guard::{cookie_value, query_param, same, Annotators, Conn, Hosts, NotYours};
use crate::pool::{Incoming, Pool, Refusal};
use crate::run::{read_run_stats, RunStats};
use crate::store::{answer_name, export_rows, parse_answer, ExportFormat, LabelRecord, Store};
use crate::transport::{spawn_transport_thread, Renderer, TransportCounters, TransportFactory};
use crate::{Stopper, WebOptions, MAX_BODY_BYTES};
use anyhow::Result;
use axum::body::Bytes;
use axum::extract::rejection::{BytesRejection, QueryRejection};
use axum::extract::{ConnectInfo, DefaultBodyLimit, Path, Query, Request, State};
use axum::http::{header, HeaderMap, HeaderValue, StatusCode, Uri};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use huge_envs::Env;
use huge_protocol::{Answer, Label};
use huge_runtime::status::{stop_requested, supervisor_gone, StatusWriter};
use huge_runtime::{RunDir, WebLabellerStatus};
use serde::Deserialize;
use serde_json::{json, Value};
use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::atomic::Ordering::Relaxed;
use std::sync::mpsc::Sender;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

const PAGE: &str = include_str!("page.html");

/// A 4xx/5xx with a JSON body `{"error": message}`.
#[derive(Debug)]
pub(crate) struct ApiError {
    status: StatusCode,
    message: String,
}

impl ApiError {
    fn new(status: StatusCode, message: impl Into<String>) -> ApiError {
        ApiError {
            status,
            message: message.into(),
        }
    }
    fn bad(message: impl Into<String>) -> ApiError {
        ApiError::new(StatusCode::BAD_REQUEST, message)
    }
    fn internal(e: impl std::fmt::Display) -> ApiError {
        tracing::error!("{e:#}");
        ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, format!("{e:#}"))
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let mut response = (self.status, Json(json!({ "error": self.message }))).into_response();
        if self.status == StatusCode::UNAUTHORIZED {
            response
                .headers_mut()
                .insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"));
        }
        response
    }
}

fn refusal(query_id: u64, why: Refusal, answer_time: Duration) -> ApiError {
    let secs = answer_time.as_secs_f64();
    match why {
        Refusal::Unknown => ApiError::new(
            StatusCode::NOT_FOUND,
            format!("unknown question {query_id}: ask GET /api/next for one"),
        ),
        Refusal::AlreadyAnswered => ApiError::new(
            StatusCode::CONFLICT,
            format!("you already answered question {query_id}; the first answer stands"),
        ),
        Refusal::AnsweredByOthers => ApiError::new(
            StatusCode::CONFLICT,
            format!("question {query_id} is already answered"),
        ),
        Refusal::Expired => ApiError::new(
            StatusCode::GONE,
            format!("question {query_id} expired: training went on without it"),
        ),
        Refusal::LeaseRanOut => ApiError::new(
            StatusCode::GONE,
            format!(
                "your time for question {query_id} ran out ({secs:.0} s); it was recorded as \
                 timed out and went back to the pool"
            ),
        ),
        Refusal::NotYours => ApiError::new(
            StatusCode::CONFLICT,
            format!("question {query_id} is not handed out to you: ask GET /api/next first"),
        ),
    }
}

/// What the lock protects: the pool and the store change together.
pub(crate) struct Inner {
    pub(crate) store: Store,
    pub(crate) pool: Pool,
    labels: Option<Sender<Label>>,
    /// Which browser holds which annotator name.
    annotators: Annotators,
    /// Answers per annotator (only names a browser holds, or the operator used).
    annotator_counts: HashMap<String, u64>,
    pub(crate) answers: u64,
    pub(crate) timed_out: u64,
    pub(crate) published: u64,
}

impl Inner {
    /// Ends leases that ran out and stores them (and expired questions) as timed out.
    fn sweep(&mut self, now: Instant, run_id: &str) {
        for t in self.pool.sweep(now) {
            let q = &t.incoming.query;
            let record = LabelRecord {
                query_id: q.id,
                answer: Answer::TimedOut,
                annotator: t.annotator.clone(),
                response_s: t.response_s,
                goal: q.goal.clone(),
                left: q.left.clone(),
                right: q.right.clone(),
                policy_version: q.policy_version,
                selector_version: q.selector_version,
                oracle: t.incoming.oracle,
                published: false,
                run_id: run_id.to_owned(),
            };
            match self.store.insert(&record) {
                Ok(_) => self.timed_out += 1,
                Err(e) => tracing::error!(query = q.id, "storing a timed-out turn: {e:#}"),
            }
        }
    }

    fn annotator_count(&mut self, name: &str) -> u64 {
        if let Some(n) = self.annotator_counts.get(name) {
            return *n;
        }
        let n = self.store.annotator_count(name).unwrap_or(0);
        self.annotator_counts.insert(name.to_owned(), n);
        n
    }
}

pub(crate) struct Shared {
    inner: Mutex<Inner>,
    options: WebOptions,
    description: String,
    stats: Mutex<RunStats>,
    counters: Arc<TransportCounters>,
    stopper: Stopper,
    /// The heartbeat's writer (made at the first beat).
    status: Mutex<Option<StatusWriter>>,
    addr: SocketAddr,
    /// The Host values requests may name.
    hosts: Hosts,
    /// Opens the export; lets a request answer as any annotator.
    operator_key: String,
    /// The annotator cookie's name: `huge_annotator_PORT` (browsers share cookies across the
    /// ports of one host; two labellers on one machine must not overwrite each other's).
    cookie_name: String,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, Inner> {
        self.inner.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn image_url(&self, query_id: u64, which: &str) -> String {
        match &self.options.token {
            Some(t) => format!("/api/image/{query_id}/{which}.png?token={t}"),
            None => format!("/api/image/{query_id}/{which}.png"),
        }
    }

    fn run_stats(&self, inner: &Inner) -> (u64, Option<f64>) {
        let stats = self.stats.lock().map(|s| s.clone()).unwrap_or_default();
        (stats.total_labels.unwrap_or(inner.published), stats.success)
    }

    /// One heartbeat: sweep, the run's numbers, the status file, the stop file.
    fn beat(&self) {
        let now = Instant::now();
        let status = {
            let mut inner = self.lock();
            inner.sweep(now, &self.options.run_id);
            WebLabellerStatus {
                labels: inner.published,
                answers: inner.answers,
                timed_out: inner.timed_out,
                queries: self.counters.queries.load(Relaxed),
                published: self.counters.published.load(Relaxed),
                pending_queries: inner.pool.len() as u64,
                leases: inner.pool.leases() as u64,
                port: self.addr.port(),
            }
        };
        let Some(run_dir) = &self.options.run_dir else {
            return;
        };
        let run = RunDir::at(run_dir);
        let stats = read_run_stats(run_dir);
        if let Ok(mut s) = self.stats.lock() {
            *s = stats;
        }
        let mut writer = self.status.lock().unwrap_or_else(|p| p.into_inner());
        let writer =
            writer.get_or_insert_with(|| StatusWriter::new(&run, &self.options.status_name, 0));
        if let Err(e) = writer.write(&status) {
            tracing::warn!("writing the status file: {e:#}");
        }
        if stop_requested(&run, true) {
            tracing::info!("the run asked its labellers to stop");
            self.stopper.stop();
        }
        if supervisor_gone(&run) {
            tracing::info!("the run's supervisor is gone: nothing more will be asked");
            self.stopper.stop();
        }
    }
}

pub(crate) struct Server {
    shared: Arc<Shared>,
    transport: TransportFactory,
    renderer: Renderer,
    labels_rx: std::sync::mpsc::Receiver<Label>,
}

impl Server {
    pub(crate) fn new(
        options: WebOptions,
        env: Box<dyn Env>,
        store: Store,
        transport: TransportFactory,
        stopper: Stopper,
        addr: SocketAddr,
    ) -> Result<Server> {
        let hosts = Hosts::new(addr, &options.allowed_hosts)?;
        let operator_key = options
            .operator_key
            .clone()
            .ok_or_else(|| anyhow::anyhow!("no operator key"))?;
        let (labels_tx, labels_rx) = std::sync::mpsc::channel();
        let published = store.published_count()?;
        let pool = Pool::new(
            options.overlap,
            options.answer_time,
            options.lease_margin,
            options.query_expiry,
        );
        let description = env.spec().description.to_owned();
        let stats = options
            .run_dir
            .as_deref()
            .map(read_run_stats)
            .unwrap_or_default();
        let renderer = Renderer {
            env,
            png_scale: options.png_scale,
            oracle: options.oracle,
        };
        let shared = Arc::new(Shared {
            inner: Mutex::new(Inner {
                store,
                pool,
                labels: Some(labels_tx),
                annotators: Annotators::new(options.max_annotators),
                annotator_counts: HashMap::new(),
                answers: 0,
                timed_out: 0,
                published,
            }),
            options,
            description,
            stats: Mutex::new(stats),
            counters: Arc::new(TransportCounters::default()),
            stopper,
            status: Mutex::new(None),
            addr,
            hosts,
            operator_key,
            cookie_name: format!("huge_annotator_{}", addr.port()),
        });
        Ok(Server {
            shared,
            transport,
            renderer,
            labels_rx,
        })
    }

    /// Serves until stopped; then publishes what is stored and not yet sent, and returns.
    pub(crate) fn run(
        self,
        runtime: tokio::runtime::Runtime,
        listener: tokio::net::TcpListener,
    ) -> Result<()> {
        let Server {
            shared,
            transport,
            renderer,
            labels_rx,
        } = self;
        let (incoming_tx, mut incoming_rx) = tokio::sync::mpsc::unbounded_channel::<Incoming>();
        let stopper = shared.stopper.clone();
        let transport_thread = spawn_transport_thread(
            transport,
            renderer,
            incoming_tx,
            labels_rx,
            shared.counters.clone(),
            shared.options.transport_poll,
            move || stopper.stop(),
        )?;
        let app = router(shared.clone());
        let served = runtime.block_on(async {
            let ingest = {
                let shared = shared.clone();
                tokio::spawn(async move {
                    while let Some(incoming) = incoming_rx.recv().await {
                        shared.lock().pool.insert(incoming);
                    }
                })
            };
            let heartbeat = {
                let shared = shared.clone();
                let mut stop = shared.stopper.0.subscribe();
                tokio::spawn(async move {
                    loop {
                        let s = shared.clone();
                        let _ = tokio::task::spawn_blocking(move || s.beat()).await;
                        let stopped = stop.wait_for(|s| *s);
                        if tokio::time::timeout(shared.options.heartbeat, stopped)
                            .await
                            .is_ok()
                        {
                            break;
                        }
                    }
                })
            };
            let limits = Limits {
                max_connections: shared.options.max_connections,
                header_timeout: shared.options.header_timeout,
                write_timeout: shared.options.request_timeout,
            };
            // Until stopped; then in-flight requests finish, lingering connections are cut
            // after 3 s.
            let stop = shared.stopper.0.subscribe();
            let served = match tokio::spawn(conn::serve(listener, app, limits, stop)).await {
                Ok(()) => Ok(()),
                Err(e) => Err(anyhow::anyhow!("the HTTP server failed: {e}")),
            };
            let _ = heartbeat.await;
            ingest.abort();
            served
        });
        // No more answers: closing the label channel lets the transport thread publish what
        // is left and end.
        shared.lock().labels = None;
        runtime.shutdown_timeout(Duration::from_secs(1));
        let transported = match transport_thread.join() {
            Ok(r) => r,
            Err(_) => Err(anyhow::anyhow!("the transport thread panicked")),
        };
        shared.beat();
        served?;
        transported
    }
}

fn router(shared: Arc<Shared>) -> Router {
    Router::new()
        .route("/", get(page))
        .route("/index.html", get(page))
        .route("/api/next", get(next))
        .route("/api/answer", post(answer))
        .route("/api/image/{query_id}/{file}", get(image))
        .route("/api/status", get(status))
        .route("/export.csv", get(export_csv))
        .route("/export.json", get(export_json))
        .fallback(not_found)
        .method_not_allowed_fallback(wrong_method)
        .layer(DefaultBodyLimit::max(MAX_BODY_BYTES))
        .layer(axum::middleware::from_fn_with_state(
            shared.clone(),
            read_body,
        ))
        .layer(axum::middleware::from_fn_with_state(shared.clone(), guard))
        .with_state(shared)
}

/// The request's token: `?token=`, `X-Huge-Token`, or `Authorization: Bearer`.
fn presented_token<'a>(query: Option<&'a str>, headers: &'a HeaderMap) -> Option<&'a str> {
    if let Some(v) = query_param(query, "token") {
        return Some(v);
    }
    if let Some(v) = headers.get("x-huge-token").and_then(|v| v.to_str().ok()) {
        return Some(v.trim());
    }
    headers
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.strip_prefix("Bearer "))
        .map(str::trim)
}

/// True if the request carries the operator key (`?key=` or `X-Huge-Operator-Key`).
fn is_operator(shared: &Shared, query: Option<&str>, headers: &HeaderMap) -> bool {
    let given = query_param(query, "key").or_else(|| {
        headers
            .get("x-huge-operator-key")
            .and_then(|v| v.to_str().ok())
            .map(str::trim)
    });
    given.is_some_and(|g| same(g.as_bytes(), shared.operator_key.as_bytes()))
}

/// A Host the labeller does not answer to (421 Misdirected Request).
fn misdirected(message: impl Into<String>) -> ApiError {
    ApiError::new(StatusCode::MISDIRECTED_REQUEST, message)
}

/// The rules every request meets before its route sees it (see the crate doc): the Host
/// allow-list, the Origin (and `Sec-Fetch-Site`) rule, then the access token.
fn check_request(shared: &Shared, request: &Request) -> Result<(), ApiError> {
    let conn = request
        .extensions()
        .get::<ConnectInfo<Conn>>()
        .map(|c| &c.0);
    let mut hosts = request.headers().get_all(header::HOST).iter();
    let host = match (hosts.next(), hosts.next()) {
        (Some(h), None) => h
            .to_str()
            .map_err(|_| misdirected("the Host header is not text"))?,
        (None, _) => {
            return Err(misdirected(
                "no Host header: send the address you reached the labeller at",
            ))
        }
        (Some(_), Some(_)) => return Err(ApiError::bad("more than one Host header")),
    };
    let shown: String = host.chars().take(100).collect();
    let foreign = || {
        misdirected(format!(
            "Host `{shown}` is not this labeller's address: open the URL `huge label --web` \
             printed (a name of this machine, or one behind a proxy, needs --allow-host NAME)"
        ))
    };
    if !shared.hosts.allows(host, conn) {
        return Err(foreign());
    }
    if let Some(authority) = request.uri().authority() {
        if !shared.hosts.allows(authority.as_str(), conn) {
            return Err(foreign());
        }
    }
    if let Some(origin) = request.headers().get(header::ORIGIN) {
        let ok = origin
            .to_str()
            .is_ok_and(|o| shared.hosts.allows_origin(o, conn));
        if !ok {
            let shown: String = String::from_utf8_lossy(origin.as_bytes())
                .chars()
                .take(100)
                .collect();
            return Err(ApiError::new(
                StatusCode::FORBIDDEN,
                format!(
                    "Origin `{shown}` is not this labeller's page: requests from other sites' \
                     pages are refused"
                ),
            ));
        }
    }
    // Browsers say where a request comes from; only the page itself may be opened from
    // elsewhere (a link), everything else must come from the page.
    let navigation = matches!(request.uri().path(), "/" | "/index.html");
    if !navigation {
        let site = request
            .headers()
            .get("sec-fetch-site")
            .and_then(|v| v.to_str().ok())
            .map(|v| v.trim().to_ascii_lowercase());
        if let Some(site @ ("cross-site" | "same-site")) = site.as_deref() {
            return Err(ApiError::new(
                StatusCode::FORBIDDEN,
                format!(
                    "a {site} request (Sec-Fetch-Site): only the labeller's own page may call \
                     {}",
                    request.uri().path()
                ),
            ));
        }
    }
    if let Some(expected) = &shared.options.token {
        let given = presented_token(request.uri().query(), request.headers());
        if !given.is_some_and(|g| same(g.as_bytes(), expected.as_bytes())) {
            return Err(ApiError::new(
                StatusCode::UNAUTHORIZED,
                "missing or wrong access token: open the URL the labeller printed \
                 (it ends in ?token=...), or send an X-Huge-Token header",
            ));
        }
    }
    Ok(())
}

async fn guard(State(shared): State<Arc<Shared>>, request: Request, next: Next) -> Response {
    let mut response = match check_request(&shared, &request) {
        Ok(()) => next.run(request).await,
        Err(e) => e.into_response(),
    };
    // No other site may frame the page (and have people click through it), browsers take
    // every answer as the type it says, links send no Referer (the URL may hold the token),
    // and nothing is cached (answers, exports, leases are all of the moment).
    let headers = response.headers_mut();
    headers.insert("x-frame-options", HeaderValue::from_static("DENY"));
    headers.insert(
        header::CONTENT_SECURITY_POLICY,
        HeaderValue::from_static("frame-ancestors 'none'"),
    );
    headers.insert(
        header::X_CONTENT_TYPE_OPTIONS,
        HeaderValue::from_static("nosniff"),
    );
    headers.insert(
        header::REFERRER_POLICY,
        HeaderValue::from_static("no-referrer"),
    );
    headers.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-store"));
    response
}

/// Reads the whole request body (at most [`MAX_BODY_BYTES`]) within the request timeout, so
/// that a client that never finishes its body holds nothing and no handler waits on it.
async fn read_body(State(shared): State<Arc<Shared>>, request: Request, next: Next) -> Response {
    use http_body_util::BodyExt;
    let (parts, body) = request.into_parts();
    let limit = shared.options.request_timeout;
    let limited = http_body_util::Limited::new(body, MAX_BODY_BYTES);
    let bytes = match tokio::time::timeout(limit, limited.collect()).await {
        Ok(Ok(collected)) => collected.to_bytes(),
        Ok(Err(e)) if e.is::<http_body_util::LengthLimitError>() => {
            return ApiError::new(
                StatusCode::PAYLOAD_TOO_LARGE,
                format!("request body too large: at most {MAX_BODY_BYTES} bytes"),
            )
            .into_response()
        }
        Ok(Err(e)) => {
            return ApiError::bad(format!("could not read the request body: {e}")).into_response()
        }
        Err(_) => {
            return ApiError::new(
                StatusCode::REQUEST_TIMEOUT,
                format!(
                    "the request body did not arrive within {:.1} s",
                    limit.as_secs_f64()
                ),
            )
            .into_response()
        }
    };
    next.run(Request::from_parts(parts, axum::body::Body::from(bytes)))
        .await
}

async fn page() -> Response {
    (
        [
            (header::CONTENT_TYPE, "text/html; charset=utf-8"),
            (header::CACHE_CONTROL, "no-store"),
        ],
        PAGE,
    )
        .into_response()
}

async fn not_found(request: Request) -> ApiError {
    ApiError::new(
        StatusCode::NOT_FOUND,
        format!(
            "no such page: {} {}",
            request.method(),
            request.uri().path()
        ),
    )
}

/// The refusal of a request that acts as an annotator it may not act as (403).
fn not_yours(name: &str, why: NotYours, max: usize) -> ApiError {
    let message = match why {
        NotYours::Taken => format!(
            "annotator `{name}` is taken by another browser: choose another name (a name \
             stays with the browser that first used it, in a cookie)"
        ),
        NotYours::Unclaimed => format!(
            "this browser does not hold annotator `{name}`: GET /api/next?annotator={name} \
             first (it gives the cookie that goes with the name)"
        ),
        NotYours::Full => format!(
            "this labeller already has its {max} annotators: no new names (ask the operator)"
        ),
    };
    ApiError::new(StatusCode::FORBIDDEN, message)
}

async fn wrong_method(request: Request) -> ApiError {
    let path = request.uri().path();
    let allowed = if path == "/api/answer" { "POST" } else { "GET" };
    ApiError::new(
        StatusCode::METHOD_NOT_ALLOWED,
        format!(
            "{} {path}: this address takes {allowed} only",
            request.method()
        ),
    )
}

/// A name or token that identifies an annotator: 1 to 64 letters, digits, `-_.@+`.
fn check_annotator(name: Option<&str>) -> Result<String, ApiError> {
    let name = name
        .map(str::trim)
        .filter(|n| !n.is_empty())
        .ok_or_else(|| {
            ApiError::bad("missing annotator: say who answers, e.g. ?annotator=alice")
        })?;
    let ok = name.chars().count() <= 64
        && name
            .chars()
            .all(|c| c.is_alphanumeric() || "-_.@+".contains(c));
    if !ok {
        return Err(ApiError::bad(format!(
            "annotator `{name}`: use 1 to 64 letters, digits or - _ . @ +"
        )));
    }
    Ok(name.to_owned())
}

async fn blocking<T: Send + 'static>(
    f: impl FnOnce() -> Result<T, ApiError> + Send + 'static,
) -> Result<T, ApiError> {
    tokio::task::spawn_blocking(f)
        .await
        .map_err(ApiError::internal)?
}

#[derive(Deserialize)]
struct NextParams {
    annotator: Option<String>,
}

async fn next(
    State(shared): State<Arc<Shared>>,
    uri: Uri,
    headers: HeaderMap,
    params: Result<Query<NextParams>, QueryRejection>,
) -> Result<Response, ApiError> {
    let Query(params) = params.map_err(|e| ApiError::bad(e.body_text()))?;
    let annotator = check_annotator(params.annotator.as_deref())?;
    let operator = is_operator(&shared, uri.query(), &headers);
    let cookie = cookie_value(&headers, &shared.cookie_name).map(str::to_owned);
    blocking(move || {
        let now = Instant::now();
        let mut inner = shared.lock();
        // The first visit as a name binds it to this browser; the operator binds nothing.
        let fresh = if operator {
            None
        } else {
            inner
                .annotators
                .claim(&annotator, cookie.as_deref())
                .map_err(|why| not_yours(&annotator, why, shared.options.max_annotators))?
        };
        inner.sweep(now, &shared.options.run_id);
        let handout = inner.pool.lease(&annotator, now);
        let count = inner.annotator_count(&annotator);
        let (total, success) = shared.run_stats(&inner);
        let mut body = json!({
            "query_id": null,
            "lease_s": null,
            "goal_png": null,
            "left_png": null,
            "right_png": null,
            "description": shared.description,
            "annotator": annotator,
            "annotator_count": count,
            "total_labels": total,
            "success": success,
            "pending": inner.pool.len(),
        });
        if let Some(h) = handout {
            let id = h.query_id;
            body["query_id"] = json!(id);
            body["lease_s"] = json!((h.answer_s * 1000.0).round() / 1000.0);
            body["resumed"] = json!(h.resumed);
            body["goal_png"] = json!(shared.image_url(id, "goal"));
            body["left_png"] = json!(shared.image_url(id, "left"));
            body["right_png"] = json!(shared.image_url(id, "right"));
            if let Some(q) = inner.pool.get(id) {
                body["policy_version"] = json!(q.query.policy_version);
                body["selector_version"] = json!(q.query.selector_version);
                // The states themselves, for scripted annotators and for research tools.
                body["goal"] = json!(q.query.goal);
                body["left_state"] = json!(q.query.left);
                body["right_state"] = json!(q.query.right);
            }
        }
        let mut response = Json(body).into_response();
        if let Some(value) = fresh {
            let cookie = format!(
                "{}={value}; Path=/; HttpOnly; SameSite=Strict; Max-Age=604800",
                shared.cookie_name
            );
            let cookie = HeaderValue::from_str(&cookie).map_err(ApiError::internal)?;
            response.headers_mut().insert(header::SET_COOKIE, cookie);
        }
        Ok(response)
    })
    .await
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct AnswerBody {
    query_id: u64,
    annotator: String,
    answer: String,
}

/// True if the request says its body is JSON (`application/json`, any parameters).
fn is_json(headers: &HeaderMap) -> bool {
    headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.split(';').next())
        .is_some_and(|t| t.trim().eq_ignore_ascii_case("application/json"))
}

async fn answer(
    State(shared): State<Arc<Shared>>,
    uri: Uri,
    headers: HeaderMap,
    body: Result<Bytes, BytesRejection>,
) -> Result<Json<Value>, ApiError> {
    // A JSON content type cannot come from a cross-site form, nor from a cross-site fetch
    // without a CORS preflight (which this server never grants).
    if !is_json(&headers) {
        return Err(ApiError::new(
            StatusCode::UNSUPPORTED_MEDIA_TYPE,
            "the body must be JSON sent with `Content-Type: application/json`",
        ));
    }
    let body = body.map_err(|e| {
        let status = e.status();
        if status == StatusCode::PAYLOAD_TOO_LARGE {
            ApiError::new(
                status,
                format!("request body too large: at most {MAX_BODY_BYTES} bytes"),
            )
        } else {
            ApiError::new(
                status,
                format!("could not read the request body: {}", e.body_text()),
            )
        }
    })?;
    let body: AnswerBody = serde_json::from_slice(&body).map_err(|e| {
        ApiError::bad(format!(
            "malformed JSON: {e}; expected {{\"query_id\": N, \"annotator\": \"NAME\", \
             \"answer\": \"left\" | \"right\" | \"dont_know\"}}"
        ))
    })?;
    let annotator = check_annotator(Some(&body.annotator))?;
    let answer = parse_answer(&body.answer).ok_or_else(|| {
        ApiError::bad(format!(
            "answer `{}`: expected left, right or dont_know (timed_out: the countdown ran out)",
            body.answer
        ))
    })?;
    let query_id = body.query_id;
    let operator = is_operator(&shared, uri.query(), &headers);
    let cookie = cookie_value(&headers, &shared.cookie_name).map(str::to_owned);
    blocking(move || {
        let now = Instant::now();
        let mut inner = shared.lock();
        // Only the browser holding the name (or the operator) answers as it.
        if !operator {
            inner
                .annotators
                .check(&annotator, cookie.as_deref())
                .map_err(|why| not_yours(&annotator, why, shared.options.max_annotators))?;
        }
        inner.sweep(now, &shared.options.run_id);
        let accepted = inner
            .pool
            .check(query_id, &annotator, answer, now)
            .map_err(|why| refusal(query_id, why, shared.options.answer_time))?;
        let q = &accepted.incoming.query;
        let record = LabelRecord {
            query_id,
            answer,
            annotator: Some(annotator.clone()),
            response_s: Some(accepted.response_s),
            goal: q.goal.clone(),
            left: q.left.clone(),
            right: q.right.clone(),
            policy_version: q.policy_version,
            selector_version: q.selector_version,
            oracle: accepted.incoming.oracle,
            published: accepted.publish,
            run_id: shared.options.run_id.clone(),
        };
        // Durable first: the row is on disk before anyone hears of the label.
        let row = inner.store.insert(&record).map_err(|e| {
            ApiError::internal(format!(
                "could not store the label (nothing was published): {e:#}"
            ))
        })?;
        inner.pool.record(query_id, &annotator, answer);
        if answer == Answer::TimedOut {
            inner.timed_out += 1;
        } else {
            inner.answers += 1;
            *inner.annotator_counts.entry(annotator.clone()).or_insert(0) += 1;
        }
        let mut published = false;
        if accepted.publish {
            inner.published += 1;
            published = match &inner.labels {
                Some(tx) => tx
                    .send(Label {
                        query: accepted.incoming.query.clone(),
                        answer,
                        stored_row: row as u64,
                    })
                    .is_ok(),
                None => false,
            };
            if !published {
                tracing::error!(query_id, "label stored but the transport is gone");
            }
        }
        let count = inner.annotator_count(&annotator);
        let (total, success) = shared.run_stats(&inner);
        Ok(Json(json!({
            "stored": true,
            "published": published,
            "query_id": query_id,
            "answer": answer_name(answer),
            "annotator": annotator,
            "annotator_count": count,
            "total_labels": total,
            "success": success,
        })))
    })
    .await
}

async fn image(
    State(shared): State<Arc<Shared>>,
    path: Result<Path<(String, String)>, axum::extract::rejection::PathRejection>,
) -> Result<Response, ApiError> {
    let Path((id, file)) = path.map_err(|e| ApiError::bad(e.body_text()))?;
    let query_id: u64 = id
        .parse()
        .map_err(|_| ApiError::bad(format!("question id `{id}` is not a number")))?;
    let which = file.strip_suffix(".png").unwrap_or("");
    let inner = shared.lock();
    let images = inner.pool.images(query_id).ok_or_else(|| {
        ApiError::new(
            StatusCode::NOT_FOUND,
            format!("no images for question {query_id}: unknown, answered or expired"),
        )
    })?;
    let png = match which {
        "left" => images.left.clone(),
        "right" => images.right.clone(),
        "goal" => images.goal.clone(),
        _ => {
            return Err(ApiError::new(
                StatusCode::NOT_FOUND,
                format!("no image `{file}`: expected left.png, right.png or goal.png"),
            ))
        }
    };
    drop(inner);
    Ok((
        [
            (header::CONTENT_TYPE, "image/png"),
            (header::CACHE_CONTROL, "no-store"),
        ],
        png.as_ref().clone(),
    )
        .into_response())
}

async fn status(State(shared): State<Arc<Shared>>) -> Result<Json<Value>, ApiError> {
    blocking(move || {
        let mut inner = shared.lock();
        inner.sweep(Instant::now(), &shared.options.run_id);
        let (total, success) = shared.run_stats(&inner);
        Ok(Json(json!({
            "description": shared.description,
            "pending": inner.pool.len(),
            "leases": inner.pool.leases(),
            "stored": inner.store.count().map_err(ApiError::internal)?,
            "answers": inner.answers,
            "timed_out": inner.timed_out,
            "published": inner.published,
            "queries_received": shared.counters.queries.load(Relaxed),
            "total_labels": total,
            "success": success,
            "overlap": shared.options.overlap,
            "annotators": inner.annotators.len(),
            "answer_s": shared.options.answer_time.as_secs_f64(),
        })))
    })
    .await
}

async fn export_in(shared: Arc<Shared>, format: ExportFormat) -> Result<Response, ApiError> {
    let text = blocking(move || {
        let rows = shared.lock().store.all().map_err(ApiError::internal)?;
        Ok(export_rows(&rows, format))
    })
    .await?;
    let (kind, name) = match format {
        ExportFormat::Csv => ("text/csv; charset=utf-8", "labels.csv"),
        ExportFormat::Json => ("application/json", "labels.json"),
    };
    Ok((
        [
            (header::CONTENT_TYPE, kind.to_owned()),
            (
                header::CONTENT_DISPOSITION,
                format!("inline; filename=\"{name}\""),
            ),
        ],
        text,
    )
        .into_response())
}

async fn export_in_for(
    shared: Arc<Shared>,
    request: Request,
    format: ExportFormat,
) -> Result<Response, ApiError> {
    // The export holds every annotator's answers and the oracle's verdicts: for the operator
    // only, not for the annotators (who hold the token) nor other local users.
    if !is_operator(&shared, request.uri().query(), request.headers()) {
        return Err(ApiError::new(
            StatusCode::FORBIDDEN,
            "the export needs the operator key `huge label --web` printed at start \
             (?key=... or an X-Huge-Operator-Key header)",
        ));
    }
    export_in(shared, format).await
}

async fn export_csv(
    State(shared): State<Arc<Shared>>,
    request: Request,
) -> Result<Response, ApiError> {
    export_in_for(shared, request, ExportFormat::Csv).await
}

async fn export_json(
    State(shared): State<Arc<Shared>>,
    request: Request,
) -> Result<Response, ApiError> {
    export_in_for(shared, request, ExportFormat::Json).await
}

/// Percent-encodes a query parameter's value.
pub(crate) fn url_encode(text: &str) -> String {
    let mut out = String::new();
    for b in text.bytes() {
        if b.is_ascii_alphanumeric() || b"-_.~".contains(&b) {
            out.push(b as char);
        } else {
            out.push_str(&format!("%{b:02X}"));
        }
    }
    out
}
