//! The web labeller's HTTP interface against an in-memory transport: what a browser (or a
//! script) can do, what it is refused, and that every stored answer is published once.

use huge_envs::four_rooms::{FourRooms, FourRoomsParams};
use huge_protocol::{Answer, Query};
use huge_web::{Labeller, MemoryHandle, MemoryTransport, Store, WebOptions};
use serde_json::{json, Value};
use std::collections::HashMap;
use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::time::{Duration, Instant};

/// A response: its status, its header lines (names in lower case) and its body.
struct Reply {
    status: u16,
    headers: Vec<(String, String)>,
    body: Vec<u8>,
}

impl Reply {
    fn header(&self, name: &str) -> Option<&str> {
        self.headers
            .iter()
            .find(|(k, _)| k == name)
            .map(|(_, v)| v.as_str())
    }
}

/// Sends `raw` as it is on a new connection and reads the response until the server closes.
fn exchange(addr: SocketAddr, raw: &[u8]) -> Reply {
    let mut stream = TcpStream::connect(addr).unwrap();
    stream
        .set_read_timeout(Some(Duration::from_secs(10)))
        .unwrap();
    stream.write_all(raw).unwrap();
    let mut raw = Vec::new();
    let _ = stream.read_to_end(&mut raw);
    parse_reply(&raw)
}

fn parse_reply(raw: &[u8]) -> Reply {
    let split = raw
        .windows(4)
        .position(|w| w == b"\r\n\r\n")
        .unwrap_or_else(|| panic!("no response head in {:?}", String::from_utf8_lossy(raw)));
    let head = String::from_utf8_lossy(&raw[..split]);
    let mut lines = head.split("\r\n");
    let status: u16 = lines
        .next()
        .unwrap()
        .split_whitespace()
        .nth(1)
        .unwrap()
        .parse()
        .unwrap();
    let headers: Vec<(String, String)> = lines
        .filter_map(|l| l.split_once(':'))
        .map(|(k, v)| (k.trim().to_ascii_lowercase(), v.trim().to_owned()))
        .collect();
    let mut body = raw[split + 4..].to_vec();
    if headers
        .iter()
        .any(|(k, v)| k == "transfer-encoding" && v.contains("chunked"))
    {
        body = dechunk(&body);
    }
    Reply {
        status,
        headers,
        body,
    }
}

/// One HTTP/1.1 request with `Connection: close` and `Host: addr` (unless `headers` has a
/// Host); returns the whole reply.
fn request(
    addr: SocketAddr,
    method: &str,
    path: &str,
    headers: &[(&str, &str)],
    body: &[u8],
) -> Reply {
    let mut head = format!(
        "{method} {path} HTTP/1.1\r\nConnection: close\r\nContent-Length: {}\r\n",
        body.len()
    );
    if !headers.iter().any(|(k, _)| k.eq_ignore_ascii_case("host")) {
        head.push_str(&format!("Host: {addr}\r\n"));
    }
    for (k, v) in headers {
        head.push_str(&format!("{k}: {v}\r\n"));
    }
    head.push_str("\r\n");
    let mut raw = head.into_bytes();
    raw.extend_from_slice(body);
    exchange(addr, &raw)
}

/// [`request`]'s status and body.
fn http(
    addr: SocketAddr,
    method: &str,
    path: &str,
    headers: &[(&str, &str)],
    body: &[u8],
) -> (u16, Vec<u8>) {
    let r = request(addr, method, path, headers, body);
    (r.status, r.body)
}

fn dechunk(mut raw: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    loop {
        let line_end = raw.windows(2).position(|w| w == b"\r\n").unwrap();
        let size = usize::from_str_radix(std::str::from_utf8(&raw[..line_end]).unwrap().trim(), 16)
            .unwrap();
        if size == 0 {
            return out;
        }
        out.extend_from_slice(&raw[line_end + 2..line_end + 2 + size]);
        raw = &raw[line_end + 4 + size..];
    }
}

fn json_of(body: &[u8]) -> Value {
    serde_json::from_slice(body)
        .unwrap_or_else(|_| panic!("not JSON: {}", String::from_utf8_lossy(body)))
}

/// The annotators' cookies, as each one's browser keeps them: (labeller, name) -> `k=v`.
static JAR: std::sync::LazyLock<std::sync::Mutex<HashMap<(SocketAddr, String), String>>> =
    std::sync::LazyLock::new(Default::default);

fn cookie_of(addr: SocketAddr, annotator: &str) -> Option<String> {
    JAR.lock()
        .unwrap()
        .get(&(addr, annotator.to_owned()))
        .cloned()
}

/// A GET as the annotator's browser: it sends the annotator's cookie (`?annotator=NAME`) and
/// keeps the one it is given.
fn get(addr: SocketAddr, path: &str) -> (u16, Value) {
    let annotator = path
        .split(['?', '&'])
        .find_map(|p| p.strip_prefix("annotator="))
        .map(str::to_owned);
    let cookie = annotator.as_deref().and_then(|a| cookie_of(addr, a));
    let headers: Vec<(&str, &str)> = cookie.iter().map(|c| ("Cookie", c.as_str())).collect();
    let r = request(addr, "GET", path, &headers, b"");
    if let (Some(a), Some(set)) = (annotator, r.header("set-cookie")) {
        let pair = set.split(';').next().unwrap().to_owned();
        JAR.lock().unwrap().insert((addr, a), pair);
    }
    (r.status, json_of(&r.body))
}

/// An answer as the annotator's browser sends it (JSON, with the annotator's cookie).
fn post(addr: SocketAddr, body: &Value) -> (u16, Value) {
    let cookie = body["annotator"].as_str().and_then(|a| cookie_of(addr, a));
    let mut headers = vec![("Content-Type", "application/json")];
    if let Some(c) = &cookie {
        headers.push(("Cookie", c));
    }
    let (s, b) = http(
        addr,
        "POST",
        "/api/answer",
        &headers,
        body.to_string().as_bytes(),
    );
    (s, json_of(&b))
}

fn query(id: u64) -> Query {
    Query {
        id,
        goal: vec![0.5, 0.5],
        left: vec![0.4, 0.4],
        right: vec![-0.5, -0.5],
        policy_version: 11,
        selector_version: 4,
    }
}

struct Fixture {
    labeller: Labeller,
    handle: MemoryHandle,
    db: std::path::PathBuf,
    _dir: tempfile::TempDir,
}

fn start(tweak: impl FnOnce(&mut WebOptions)) -> Fixture {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("labels.sqlite");
    let mut options = WebOptions::new(db.clone());
    options.bind = "127.0.0.1:0".parse().unwrap();
    options.run_id = "test-run".into();
    tweak(&mut options);
    let (transport, handle) = MemoryTransport::new();
    let env = Box::new(FourRooms::new(FourRoomsParams::default()).unwrap());
    let labeller = Labeller::start(options, env, transport.factory()).unwrap();
    Fixture {
        labeller,
        handle,
        db,
        _dir: dir,
    }
}

/// Asks for a question until one is handed out (queries reach the pool asynchronously).
fn next_question(addr: SocketAddr, annotator: &str) -> Value {
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        let (status, body) = get(addr, &format!("/api/next?annotator={annotator}"));
        assert_eq!(status, 200, "{body}");
        if !body["query_id"].is_null() {
            return body;
        }
        assert!(Instant::now() < deadline, "no question was handed out");
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn wait_published(handle: &MemoryHandle, n: usize) -> Vec<huge_protocol::Label> {
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        let p = handle.published();
        if p.len() >= n || Instant::now() > deadline {
            return p;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn an_answer_is_stored_with_its_context_and_published_once() {
    let f = start(|_| {});
    let addr = f.labeller.addr();
    f.handle.push(query(7));
    let q = next_question(addr, "alice");
    assert_eq!(q["query_id"], 7);
    assert_eq!(q["left_state"], json!([0.4f32, 0.4f32]));
    for which in ["left", "right", "goal"] {
        let (status, png) = http(
            addr,
            "GET",
            q[format!("{which}_png")].as_str().unwrap(),
            &[],
            b"",
        );
        assert_eq!(status, 200);
        assert_eq!(&png[1..4], b"PNG");
    }
    let (status, body) = post(
        addr,
        &json!({"query_id": 7, "annotator": "alice", "answer": "left"}),
    );
    assert_eq!(status, 200, "{body}");
    assert_eq!(body["annotator_count"], 1);
    let published = wait_published(&f.handle, 1);
    assert_eq!(published.len(), 1);
    assert_eq!(
        (published[0].query.id, published[0].answer),
        (7, Answer::Left)
    );
    let rows = Store::open(&f.db).unwrap().all().unwrap();
    assert_eq!(rows.len(), 1);
    let r = &rows[0];
    assert_eq!(
        (r.answer.as_str(), r.annotator.as_deref()),
        ("left", Some("alice"))
    );
    assert_eq!((r.policy_version, r.selector_version), (11, 4));
    assert!(r.published && r.response_s.is_some());
}

#[test]
fn two_annotators_are_never_handed_the_same_question() {
    let f = start(|_| {});
    let addr = f.labeller.addr();
    f.handle.push(query(1));
    f.handle.push(query(2));
    let a = next_question(addr, "alice");
    let b = next_question(addr, "bob");
    assert_ne!(a["query_id"], b["query_id"]);
    let (_, c) = get(addr, "/api/next?annotator=carol");
    assert!(c["query_id"].is_null(), "both questions are out: {c}");
}

#[test]
fn bad_requests_get_a_4xx_with_a_message_and_change_nothing() {
    let f = start(|_| {});
    let addr = f.labeller.addr();
    f.handle.push(query(3));
    let q = next_question(addr, "alice");
    let id = q["query_id"].as_u64().unwrap();
    get(addr, "/api/next?annotator=bob");
    let cases: Vec<(Value, u16)> = vec![
        (
            json!({"query_id": 999, "annotator": "alice", "answer": "left"}),
            404,
        ),
        (
            json!({"query_id": id, "annotator": "bob", "answer": "left"}),
            409,
        ),
        (
            json!({"query_id": id, "annotator": "alice", "answer": "maybe"}),
            400,
        ),
        (
            json!({"query_id": id, "annotator": "al ice", "answer": "left"}),
            400,
        ),
        (
            json!({"query_id": "x", "annotator": "alice", "answer": "left"}),
            400,
        ),
        (
            json!({"query_id": id, "annotator": "alice", "answer": "left", "extra": 1}),
            400,
        ),
    ];
    for (body, expected) in cases {
        let (status, reply) = post(addr, &body);
        assert!(
            status / 100 == 4 && reply["error"].as_str().is_some_and(|e| !e.is_empty()),
            "{body} got {status} {reply}"
        );
        assert_eq!(status, expected, "{body}: {reply}");
    }
    let (status, reply) = http(
        addr,
        "POST",
        "/api/answer",
        &[("Content-Type", "application/json")],
        b"{not json",
    );
    assert_eq!(status, 400, "{}", String::from_utf8_lossy(&reply));
    let big = vec![b' '; huge_web::MAX_BODY_BYTES + 1];
    let (status, _) = http(
        addr,
        "POST",
        "/api/answer",
        &[("Content-Type", "application/json")],
        &big,
    );
    assert_eq!(status, 413);
    assert_eq!(
        Store::open(&f.db).unwrap().count().unwrap(),
        0,
        "nothing was stored"
    );
    // The question is still alice's to answer, once.
    let (status, _) = post(
        addr,
        &json!({"query_id": id, "annotator": "alice", "answer": "right"}),
    );
    assert_eq!(status, 200);
    let (status, reply) = post(
        addr,
        &json!({"query_id": id, "annotator": "alice", "answer": "left"}),
    );
    assert!(
        status == 409 || status == 404,
        "a second answer: {status} {reply}"
    );
    assert_eq!(wait_published(&f.handle, 1).len(), 1);
    std::thread::sleep(Duration::from_millis(200));
    assert_eq!(f.handle.published().len(), 1, "published exactly once");
    assert_eq!(Store::open(&f.db).unwrap().count().unwrap(), 1);
}

#[test]
fn a_question_not_answered_in_time_is_stored_as_timed_out_and_handed_out_again() {
    let f = start(|o| {
        o.answer_time = Duration::from_millis(300);
        o.lease_margin = Duration::from_millis(100);
    });
    let addr = f.labeller.addr();
    f.handle.push(query(5));
    let first = next_question(addr, "alice");
    std::thread::sleep(Duration::from_millis(600));
    let (status, reply) = post(
        addr,
        &json!({"query_id": 5, "annotator": "alice", "answer": "left"}),
    );
    assert_eq!(status, 410, "a late answer: {reply}");
    let again = next_question(addr, "bob");
    assert_eq!(
        first["query_id"], again["query_id"],
        "the question went back to the pool"
    );
    let rows = Store::open(&f.db).unwrap().all().unwrap();
    assert_eq!(rows.iter().filter(|r| r.answer == "timed_out").count(), 1);
    assert!(
        rows.iter().all(|r| !r.published),
        "a timeout is not sent as a label"
    );
}

#[test]
fn with_a_token_every_request_must_carry_it() {
    let f = start(|o| o.token = Some("s3cret".into()));
    let addr = f.labeller.addr();
    let (status, body) = get(addr, "/api/status");
    assert_eq!(status, 401, "{body}");
    let (status, _) = get(addr, "/api/status?token=wrong");
    assert_eq!(status, 401);
    let (status, _) = get(addr, "/api/status?token=s3cret");
    assert_eq!(status, 200);
    let (status, _) = http(addr, "GET", "/", &[("X-Huge-Token", "s3cret")], b"");
    assert_eq!(status, 200);
    assert!(f
        .labeller
        .url(Some("bob"))
        .ends_with("?annotator=bob&token=s3cret"));
}

#[test]
fn any_address_but_loopback_needs_a_token() {
    let err = huge_web::check_bind("0.0.0.0:8080".parse().unwrap(), None).unwrap_err();
    assert!(err.to_string().contains("--token"), "{err}");
    huge_web::check_bind("0.0.0.0:8080".parse().unwrap(), Some("abc")).unwrap();
    huge_web::check_bind("127.0.0.1:8080".parse().unwrap(), None).unwrap();
    assert!(huge_web::check_bind("127.0.0.1:8080".parse().unwrap(), Some("a b")).is_err());
}

#[test]
fn the_export_has_every_row_in_csv_and_json() {
    let f = start(|_| {});
    let addr = f.labeller.addr();
    f.handle.push(query(8));
    next_question(addr, "alice");
    post(
        addr,
        &json!({"query_id": 8, "annotator": "alice", "answer": "dont_know"}),
    );
    let key = f.labeller.operator_key().to_owned();
    let (status, csv) = http(addr, "GET", &format!("/export.csv?key={key}"), &[], b"");
    assert_eq!(status, 200);
    let csv = String::from_utf8(csv).unwrap();
    assert_eq!(csv.lines().count(), 2, "{csv}");
    assert!(csv.lines().nth(1).unwrap().contains(",dont_know,alice,"));
    let (status, body) = get(addr, &format!("/export.json?key={key}"));
    assert_eq!(status, 200);
    assert_eq!(body[0]["answer"], "dont_know");
    assert_eq!(body[0]["left_state"], json!([0.4, 0.4]));
}

#[test]
fn unknown_pages_get_a_404_with_a_message() {
    let f = start(|_| {});
    let (status, body) = get(f.labeller.addr(), "/nope");
    assert_eq!(status, 404);
    assert!(body["error"].as_str().unwrap().contains("/nope"));
}

#[test]
fn an_answer_never_tells_the_page_whether_the_oracle_agrees() {
    let f = start(|_| {});
    let addr = f.labeller.addr();
    f.handle.push(query(9));
    next_question(addr, "alice");
    let (status, body) = post(
        addr,
        &json!({"query_id": 9, "annotator": "alice", "answer": "right"}),
    );
    assert_eq!(status, 200, "{body}");
    let fields: Vec<&String> = body.as_object().unwrap().keys().collect();
    assert!(
        fields.iter().all(|k| !k.contains("oracle")),
        "the reply tells the annotator about the oracle: {body}"
    );
    let rows = Store::open(&f.db).unwrap().all().unwrap();
    assert_eq!(
        rows[0].oracle_agrees,
        Some(false),
        "the researcher still finds it in the database"
    );
}

#[test]
fn an_answer_without_a_json_content_type_is_refused_with_415_and_stores_nothing() {
    let f = start(|_| {});
    let addr = f.labeller.addr();
    f.handle.push(query(4));
    next_question(addr, "alice");
    let body = json!({"query_id": 4, "annotator": "alice", "answer": "left"}).to_string();
    let cookie = cookie_of(addr, "alice").unwrap_or_default();
    for content_type in [
        Some("text/plain"),
        Some("application/x-www-form-urlencoded"),
        Some("multipart/form-data; boundary=x"),
        Some("application/jsonp"),
        None,
    ] {
        let mut headers: Vec<(&str, &str)> =
            content_type.iter().map(|t| ("Content-Type", *t)).collect();
        headers.push(("Cookie", &cookie));
        let (status, reply) = http(addr, "POST", "/api/answer", &headers, body.as_bytes());
        let reply = json_of(&reply);
        assert_eq!(status, 415, "{content_type:?}: {reply}");
        assert!(
            reply["error"]
                .as_str()
                .unwrap()
                .contains("application/json"),
            "{reply}"
        );
    }
    assert_eq!(Store::open(&f.db).unwrap().count().unwrap(), 0);
    assert!(f.handle.published().is_empty());
    // A charset parameter is fine.
    let (status, reply) = http(
        addr,
        "POST",
        "/api/answer",
        &[
            ("Content-Type", "Application/JSON; charset=utf-8"),
            ("Cookie", &cookie),
        ],
        body.as_bytes(),
    );
    assert_eq!(status, 200, "{}", String::from_utf8_lossy(&reply));
}

/// A 4xx whose body is `{"error": "..."}`, not empty.
fn assert_refused(r: &Reply, expected: &[u16], what: &str) {
    let body = json_of(&r.body);
    assert!(
        expected.contains(&r.status) && body["error"].as_str().is_some_and(|e| !e.is_empty()),
        "{what}: got {} {body}",
        r.status
    );
}

#[test]
fn a_request_with_a_foreign_host_is_refused_and_changes_nothing() {
    let f = start(|_| {});
    let addr = f.labeller.addr();
    let port = addr.port();
    f.handle.push(query(6));
    next_question(addr, "alice");
    let answer = json!({"query_id": 6, "annotator": "alice", "answer": "left"}).to_string();
    let cookie = cookie_of(addr, "alice").unwrap_or_default();
    let foreign = [
        "evil.example.com".to_owned(),
        format!("evil.example.com:{port}"),
        format!("127.0.0.1.evil.example.com:{port}"),
        "127.0.0.1".to_owned(),
        "127.0.0.1:1".to_owned(),
        "localhost".to_owned(),
        format!("localhost:{port}.evil.example.com"),
        String::new(),
    ];
    for host in &foreign {
        let r = request(addr, "GET", "/", &[("Host", host)], b"");
        assert_refused(&r, &[421, 403], &format!("GET / with Host {host:?}"));
        let r = request(
            addr,
            "GET",
            "/api/next?annotator=bob",
            &[("Host", host)],
            b"",
        );
        assert_refused(
            &r,
            &[421, 403],
            &format!("GET /api/next with Host {host:?}"),
        );
        let r = request(
            addr,
            "POST",
            "/api/answer",
            &[
                ("Host", host),
                ("Content-Type", "application/json"),
                ("Cookie", &cookie),
            ],
            answer.as_bytes(),
        );
        assert_refused(&r, &[421, 403], &format!("POST with Host {host:?}"));
    }
    // Two Host headers, the first one right.
    let two = format!(
        "GET /api/status HTTP/1.1\r\nHost: {addr}\r\nHost: evil.example.com\r\nConnection: close\r\n\r\n"
    );
    assert_refused(
        &exchange(addr, two.as_bytes()),
        &[400, 421, 403],
        "two Hosts",
    );
    let none = "GET /api/status HTTP/1.1\r\nConnection: close\r\n\r\n";
    assert_refused(
        &exchange(addr, none.as_bytes()),
        &[400, 421, 403],
        "no Host",
    );
    assert_eq!(Store::open(&f.db).unwrap().count().unwrap(), 0);
    assert!(f.handle.published().is_empty());
    for host in [
        format!("127.0.0.1:{port}"),
        format!("localhost:{port}"),
        format!("LocalHost:{port}"),
        format!("[::1]:{port}"),
    ] {
        let r = request(addr, "GET", "/api/status", &[("Host", &host)], b"");
        assert_eq!(r.status, 200, "Host {host}");
    }
    let (status, reply) = post(addr, &serde_json::from_str(&answer).unwrap());
    assert_eq!(status, 200, "{reply}");
}

#[test]
fn host_names_given_in_the_options_are_allowed_too() {
    let f = start(|o| {
        o.allowed_hosts = vec!["Labels.Example.org".into(), "proxy.example.org:8443".into()];
    });
    let addr = f.labeller.addr();
    let port = addr.port();
    for (host, allowed) in [
        ("labels.example.org".to_owned(), true),
        (format!("labels.example.org:{port}"), true),
        ("proxy.example.org:8443".to_owned(), true),
        ("proxy.example.org".to_owned(), false),
        (format!("proxy.example.org:{port}"), false),
        ("other.example.org".to_owned(), false),
        ("labels.example.org:1".to_owned(), false),
    ] {
        let r = request(addr, "GET", "/api/status", &[("Host", &host)], b"");
        if allowed {
            assert_eq!(r.status, 200, "Host {host}");
        } else {
            assert_refused(&r, &[421, 403], &format!("Host {host}"));
        }
    }
    for bad in [
        "http://labels.example.org",
        "labels.example.org/x",
        "",
        "a b",
    ] {
        let dir = tempfile::tempdir().unwrap();
        let mut options = WebOptions::new(dir.path().join("labels.sqlite"));
        options.bind = "127.0.0.1:0".parse().unwrap();
        options.allowed_hosts = vec![bad.into()];
        let (transport, _handle) = MemoryTransport::new();
        let env = Box::new(FourRooms::new(FourRoomsParams::default()).unwrap());
        assert!(
            Labeller::start(options, env, transport.factory()).is_err(),
            "allowed host {bad:?}"
        );
    }
}

#[test]
fn a_request_from_another_sites_page_is_refused_with_403_and_stores_nothing() {
    let f = start(|_| {});
    let addr = f.labeller.addr();
    let port = addr.port();
    f.handle.push(query(10));
    next_question(addr, "alice");
    let answer = json!({"query_id": 10, "annotator": "alice", "answer": "left"}).to_string();
    let json_type = ("Content-Type", "application/json");
    let cookie = cookie_of(addr, "alice").unwrap_or_default();
    for origin in [
        "http://evil.example.com".to_owned(),
        "null".to_owned(),
        "http://127.0.0.1:1".to_owned(),
        format!("http://localhost:{port}.evil.example.com"),
        format!("http://127.0.0.1:{port}/path"),
        format!("ftp://127.0.0.1:{port}"),
    ] {
        let r = request(
            addr,
            "POST",
            "/api/answer",
            &[json_type, ("Cookie", &cookie), ("Origin", &origin)],
            answer.as_bytes(),
        );
        assert_refused(&r, &[403], &format!("Origin {origin}"));
        let r = request(
            addr,
            "GET",
            "/api/next?annotator=alice",
            &[("Origin", &origin)],
            b"",
        );
        assert_refused(&r, &[403], &format!("GET with Origin {origin}"));
    }
    for site in ["cross-site", "same-site"] {
        let r = request(
            addr,
            "POST",
            "/api/answer",
            &[json_type, ("Cookie", &cookie), ("Sec-Fetch-Site", site)],
            answer.as_bytes(),
        );
        assert_refused(&r, &[403], &format!("Sec-Fetch-Site {site}"));
        let r = request(
            addr,
            "GET",
            "/export.json",
            &[("Sec-Fetch-Site", site)],
            b"",
        );
        assert_refused(&r, &[403], &format!("export with Sec-Fetch-Site {site}"));
    }
    assert_eq!(Store::open(&f.db).unwrap().count().unwrap(), 0);
    assert!(f.handle.published().is_empty());
    // A link from another site may open the page itself.
    let (status, _) = http(addr, "GET", "/", &[("Sec-Fetch-Site", "cross-site")], b"");
    assert_eq!(status, 200);
    // The page's own requests carry its origin.
    let origin = format!("http://127.0.0.1:{port}");
    let r = request(
        addr,
        "POST",
        "/api/answer",
        &[
            json_type,
            ("Cookie", &cookie),
            ("Origin", &origin),
            ("Sec-Fetch-Site", "same-origin"),
        ],
        answer.as_bytes(),
    );
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
}

#[test]
fn the_export_needs_the_operator_key_the_labeller_printed() {
    let f = start(|_| {});
    let addr = f.labeller.addr();
    f.handle.push(query(12));
    next_question(addr, "alice");
    post(
        addr,
        &json!({"query_id": 12, "annotator": "alice", "answer": "left"}),
    );
    let key = f.labeller.operator_key().to_owned();
    assert!(
        key.len() == 32 && key.bytes().all(|b| b.is_ascii_hexdigit()),
        "128 random bits: {key}"
    );
    for path in ["/export.csv", "/export.json"] {
        assert_refused(&request(addr, "GET", path, &[], b""), &[401, 403], path);
        let wrong = format!("{path}?key=0123456789abcdef0123456789abcdef");
        assert_refused(&request(addr, "GET", &wrong, &[], b""), &[401, 403], &wrong);
        let r = request(addr, "GET", path, &[("X-Huge-Operator-Key", &key)], b"");
        assert_eq!(r.status, 200, "{path} with the key in a header");
    }
    let url = f.labeller.export_url(huge_web::ExportFormat::Json);
    let path = &url[url.find("/export.json").expect(&url)..];
    let (status, rows) = get(addr, path);
    assert_eq!((status, rows[0]["answer"].as_str()), (200, Some("left")));
    let other = start(|_| {});
    assert_ne!(other.labeller.operator_key(), key, "a key per labeller");
}

#[test]
fn with_a_token_the_export_needs_the_operator_key_as_well() {
    let f = start(|o| o.token = Some("s3cret".into()));
    let addr = f.labeller.addr();
    let r = request(addr, "GET", "/export.json?token=s3cret", &[], b"");
    assert_refused(&r, &[401, 403], "the annotators' token alone");
    let key = f.labeller.operator_key().to_owned();
    let (status, _) = get(addr, &format!("/export.json?token=s3cret&key={key}"));
    assert_eq!(status, 200);
    let r = request(addr, "GET", &format!("/export.json?key={key}"), &[], b"");
    assert_eq!(r.status, 401, "the key does not replace the token");
    let url = f.labeller.export_url(huge_web::ExportFormat::Csv);
    assert!(
        url.contains("token=s3cret") && url.contains(&format!("key={key}")),
        "{url}"
    );
}

#[test]
fn an_annotator_name_belongs_to_the_browser_that_claimed_it_first() {
    let f = start(|o| o.token = Some("s3cret".into()));
    let addr = f.labeller.addr();
    let first = request(
        addr,
        "GET",
        "/api/next?annotator=alice&token=s3cret",
        &[],
        b"",
    );
    assert_eq!(first.status, 200);
    let set = first
        .header("set-cookie")
        .expect("a cookie on the first visit");
    let (pair, attributes) = set.split_once(';').unwrap();
    let (name, value) = pair.split_once('=').unwrap();
    assert_eq!(name, format!("huge_annotator_{}", addr.port()));
    assert!(
        value.len() == 32 && value.bytes().all(|b| b.is_ascii_hexdigit()),
        "128 random bits: {value}"
    );
    for attribute in ["HttpOnly", "SameSite=Strict", "Path=/"] {
        assert!(attributes.contains(attribute), "{set}");
    }
    let alice = pair.to_owned();
    f.handle.push(query(13));
    let deadline = Instant::now() + Duration::from_secs(10);
    let id = loop {
        let again = request(
            addr,
            "GET",
            "/api/next?annotator=alice&token=s3cret",
            &[("Cookie", &alice)],
            b"",
        );
        assert_eq!(again.status, 200);
        assert!(
            again.header("set-cookie").is_none(),
            "the same browser keeps its cookie"
        );
        if let Some(id) = json_of(&again.body)["query_id"].as_u64() {
            break id;
        }
        assert!(Instant::now() < deadline, "no question was handed out");
        std::thread::sleep(Duration::from_millis(20));
    };
    // Another browser (no cookie, someone else's, a made-up one), the token notwithstanding.
    let bob = request(
        addr,
        "GET",
        "/api/next?annotator=bob&token=s3cret",
        &[],
        b"",
    );
    let bob = bob
        .header("set-cookie")
        .unwrap()
        .split(';')
        .next()
        .unwrap()
        .to_owned();
    let made_up = format!(
        "huge_annotator_{}=0123456789abcdef0123456789abcdef",
        addr.port()
    );
    let answer = json!({"query_id": id, "annotator": "alice", "answer": "left"}).to_string();
    for cookie in [None, Some(bob.as_str()), Some(made_up.as_str())] {
        let mut headers = vec![("X-Huge-Token", "s3cret")];
        headers.extend(cookie.map(|c| ("Cookie", c)));
        let r = request(addr, "GET", "/api/next?annotator=alice", &headers, b"");
        assert_refused(&r, &[403], &format!("claiming alice with {cookie:?}"));
        assert!(r.header("set-cookie").is_none());
        headers.push(("Content-Type", "application/json"));
        let r = request(addr, "POST", "/api/answer", &headers, answer.as_bytes());
        assert_refused(&r, &[403], &format!("answering as alice with {cookie:?}"));
    }
    assert_eq!(Store::open(&f.db).unwrap().count().unwrap(), 0);
    assert!(f.handle.published().is_empty());
    // Alice's browser answers; the operator key may act as anyone.
    let r = request(
        addr,
        "POST",
        "/api/answer",
        &[
            ("X-Huge-Token", "s3cret"),
            ("Content-Type", "application/json"),
            ("Cookie", &alice),
        ],
        answer.as_bytes(),
    );
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    f.handle.push(query(14));
    let key = f.labeller.operator_key().to_owned();
    let deadline = Instant::now() + Duration::from_secs(10);
    let q = loop {
        let r = request(
            addr,
            "GET",
            "/api/next?annotator=alice&token=s3cret",
            &[("X-Huge-Operator-Key", &key)],
            b"",
        );
        assert_eq!(r.status, 200);
        assert!(
            r.header("set-cookie").is_none(),
            "the operator claims nothing"
        );
        let q = json_of(&r.body);
        if !q["query_id"].is_null() {
            break q;
        }
        assert!(Instant::now() < deadline);
        std::thread::sleep(Duration::from_millis(20));
    };
    let answer = json!({"query_id": q["query_id"], "annotator": "alice", "answer": "right"});
    let r = request(
        addr,
        "POST",
        "/api/answer",
        &[
            ("X-Huge-Token", "s3cret"),
            ("Content-Type", "application/json"),
            ("X-Huge-Operator-Key", &key),
        ],
        answer.to_string().as_bytes(),
    );
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    assert_eq!(Store::open(&f.db).unwrap().count().unwrap(), 2);
}

#[test]
fn the_labeller_tracks_a_bounded_number_of_annotators_with_bounded_names() {
    let f = start(|o| o.max_annotators = 3);
    let addr = f.labeller.addr();
    for name in ["a1", "a2", "a3"] {
        let (status, body) = get(addr, &format!("/api/next?annotator={name}"));
        assert_eq!(status, 200, "{body}");
    }
    let r = request(addr, "GET", "/api/next?annotator=a4", &[], b"");
    assert_refused(&r, &[403, 429, 503], "a fourth annotator");
    assert!(r.header("set-cookie").is_none());
    let (status, _) = get(addr, "/api/next?annotator=a1");
    assert_eq!(status, 200, "the known ones go on");
    let long = "x".repeat(65);
    let r = request(
        addr,
        "GET",
        &format!("/api/next?annotator={long}"),
        &[],
        b"",
    );
    assert_refused(&r, &[400], "a 65-character name");
    let (_, status) = get(addr, "/api/status");
    assert_eq!(status["annotators"], 3, "{status}");
}

/// A run directory as `huge annotate` reads it: the config and the run id.
fn run_dir_for_annotate(dir: &std::path::Path) {
    let config = concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/four_rooms.toml");
    std::fs::copy(config, dir.join("config.toml")).unwrap();
    std::fs::create_dir_all(dir.join("control")).unwrap();
    std::fs::write(dir.join("control/run_id"), "r1-test").unwrap();
}

#[test]
fn the_scripted_annotator_answers_with_the_cookie_it_was_given() {
    let f = start(|_| {});
    for id in 21..24 {
        f.handle.push(query(id));
    }
    let run = tempfile::tempdir().unwrap();
    run_dir_for_annotate(run.path());
    let options = huge_web::scripted::ScriptedOptions {
        url: f.labeller.url(None),
        token: None,
        annotator: "bot".into(),
        max_labels: Some(3),
    };
    let counts = huge_web::scripted::annotate(run.path(), &options).unwrap();
    assert_eq!((counts.answers(), counts.refused), (3, 0), "{counts:?}");
    let rows = Store::open(&f.db).unwrap().all().unwrap();
    assert_eq!(rows.len(), 3);
    assert!(rows.iter().all(|r| r.annotator.as_deref() == Some("bot")));
    assert_eq!(wait_published(&f.handle, 3).len(), 3);
    // A second annotator under the same name is another browser: refused, with the reason.
    let err = huge_web::scripted::annotate(run.path(), &options).unwrap_err();
    assert!(err.to_string().contains("taken"), "{err:#}");
}

#[test]
fn the_scripted_annotator_outlives_a_labeller_that_vanishes_between_question_and_answer() {
    let run = tempfile::tempdir().unwrap();
    run_dir_for_annotate(run.path());
    // A labeller that hands out one question, closes its port before the answer comes, and
    // whose run then stops.
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = listener.local_addr().unwrap();
    let stop_file = run.path().join("control/stop");
    let labeller = std::thread::spawn(move || {
        let (mut stream, _) = listener.accept().unwrap();
        let mut request = [0u8; 4096];
        let _ = stream.read(&mut request).unwrap();
        let body = json!({"query_id": 7, "goal": [0.5, 0.5],
            "left_state": [0.4, 0.4], "right_state": [-0.5, -0.5]})
        .to_string();
        let reply = format!(
            "HTTP/1.1 200 OK\r\nContent-Type: application/json\r\nContent-Length: {}\r\n\
             Connection: close\r\n\r\n{body}",
            body.len()
        );
        stream.write_all(reply.as_bytes()).unwrap();
        drop(stream);
        drop(listener);
        std::thread::sleep(Duration::from_secs(1));
        std::fs::write(stop_file, "").unwrap();
    });
    let options = huge_web::scripted::ScriptedOptions {
        url: format!("http://{addr}/"),
        token: None,
        annotator: "bot".into(),
        max_labels: None,
    };
    let counts = huge_web::scripted::annotate(run.path(), &options).unwrap();
    labeller.join().unwrap();
    assert_eq!((counts.answers(), counts.unsent), (0, 1), "{counts:?}");
}

/// Waits until the server closes `stream` (EOF, a reset, or a response it sends before closing);
/// returns how long that took, or None if it stayed open for `patience`. `feed` is written
/// every 100 ms meanwhile (a client trickling its request).
fn wait_closed(stream: &mut TcpStream, feed: &[u8], patience: Duration) -> Option<Duration> {
    let start = Instant::now();
    stream
        .set_read_timeout(Some(Duration::from_millis(100)))
        .unwrap();
    let mut buf = [0u8; 1024];
    while start.elapsed() < patience {
        if !feed.is_empty() && stream.write_all(feed).is_err() {
            return Some(start.elapsed());
        }
        match stream.read(&mut buf) {
            Ok(_) => return Some(start.elapsed()),
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) => {}
            Err(_) => return Some(start.elapsed()),
        }
    }
    None
}

#[test]
fn a_client_that_holds_a_connection_without_sending_is_cut_after_a_few_seconds() {
    let defaults = WebOptions::new("labels.sqlite".into());
    assert!(
        defaults.header_timeout <= Duration::from_secs(10),
        "a few seconds"
    );
    let f = start(|o| o.header_timeout = Duration::from_millis(500));
    let addr = f.labeller.addr();
    // Nothing at all.
    let mut idle = TcpStream::connect(addr).unwrap();
    let took = wait_closed(&mut idle, b"", Duration::from_secs(5)).expect("cut");
    assert!(took >= Duration::from_millis(300), "cut too soon: {took:?}");
    // A request head that never ends, a header line every 100 ms (slowloris).
    let mut slow = TcpStream::connect(addr).unwrap();
    slow.write_all(format!("GET /api/status HTTP/1.1\r\nHost: {addr}\r\n").as_bytes())
        .unwrap();
    let took = wait_closed(&mut slow, b"X-Slow: 1\r\n", Duration::from_secs(5));
    assert!(took.is_some(), "a trickling head kept its connection");
    // A kept-alive connection that goes quiet after a request.
    let mut kept = TcpStream::connect(addr).unwrap();
    kept.write_all(format!("GET /api/status HTTP/1.1\r\nHost: {addr}\r\n\r\n").as_bytes())
        .unwrap();
    kept.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let mut buf = [0u8; 4096];
    let n = kept.read(&mut buf).unwrap();
    assert!(buf[..n].starts_with(b"HTTP/1.1 200"));
    std::thread::sleep(Duration::from_millis(50));
    let took = wait_closed(&mut kept, b"", Duration::from_secs(5));
    assert!(took.is_some(), "an idle kept-alive connection stayed open");
}

#[test]
fn an_answer_whose_body_never_arrives_is_refused_with_408_and_stores_nothing() {
    let f = start(|o| o.request_timeout = Duration::from_millis(500));
    let addr = f.labeller.addr();
    f.handle.push(query(15));
    next_question(addr, "alice");
    let cookie = cookie_of(addr, "alice").unwrap();
    let mut stream = TcpStream::connect(addr).unwrap();
    stream
        .set_read_timeout(Some(Duration::from_secs(5)))
        .unwrap();
    let head = format!(
        "POST /api/answer HTTP/1.1\r\nHost: {addr}\r\nContent-Type: application/json\r\n\
         Cookie: {cookie}\r\nContent-Length: 200\r\nConnection: close\r\n\r\n{{\"query_id\""
    );
    stream.write_all(head.as_bytes()).unwrap();
    let start = Instant::now();
    let mut raw = Vec::new();
    let _ = stream.read_to_end(&mut raw);
    assert!(!raw.is_empty(), "no reply within 5 s");
    assert!(start.elapsed() < Duration::from_secs(3));
    assert_refused(&parse_reply(&raw), &[408], "a body that never arrives");
    assert_eq!(Store::open(&f.db).unwrap().count().unwrap(), 0);
}

#[test]
fn connections_beyond_the_cap_wait_until_one_closes() {
    let defaults = WebOptions::new("labels.sqlite".into());
    assert!((16..=256).contains(&defaults.max_connections));
    let f = start(|o| {
        o.max_connections = 2;
        o.header_timeout = Duration::from_secs(30);
    });
    let addr = f.labeller.addr();
    let first = TcpStream::connect(addr).unwrap();
    let _second = TcpStream::connect(addr).unwrap();
    std::thread::sleep(Duration::from_millis(200));
    let mut third = TcpStream::connect(addr).unwrap();
    third
        .write_all(
            format!("GET /api/status HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n")
                .as_bytes(),
        )
        .unwrap();
    third
        .set_read_timeout(Some(Duration::from_millis(700)))
        .unwrap();
    let mut buf = [0u8; 16];
    match third.read(&mut buf) {
        Err(e)
            if matches!(
                e.kind(),
                std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
            ) => {}
        other => panic!("a third connection was served beside two: {other:?}"),
    }
    drop(first);
    third
        .set_read_timeout(Some(Duration::from_secs(5)))
        .unwrap();
    let mut raw = buf[..0].to_vec();
    third.read_to_end(&mut raw).unwrap();
    assert_eq!(parse_reply(&raw).status, 200);
}

#[test]
fn a_labeller_on_every_address_answers_to_the_address_it_was_reached_at() {
    let f = start(|o| {
        o.bind = "0.0.0.0:0".parse().unwrap();
        o.token = Some("t0ken".into());
    });
    let port = f.labeller.addr().port();
    // 127.0.0.2 is one of this machine's (loopback) addresses, not one named in the options.
    let reached: SocketAddr = format!("127.0.0.2:{port}").parse().unwrap();
    let r = request(reached, "GET", "/api/status?token=t0ken", &[], b"");
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    let other = format!("127.0.0.3:{port}");
    let r = request(
        reached,
        "GET",
        "/api/status?token=t0ken",
        &[("Host", &other)],
        b"",
    );
    assert_refused(&r, &[421, 403], "an address it was not reached at");
}

/// A request made of arbitrary parts: `{alice}` and `{origin}` in a header value stand for a
/// real annotator's cookie and the labeller's own origin (to reach past the first checks).
#[derive(Clone, Debug)]
struct AnyRequest {
    method: &'static str,
    path: String,
    headers: Vec<(&'static str, String)>,
    body: Vec<u8>,
}

fn arbitrary_request() -> impl proptest::strategy::Strategy<Value = AnyRequest> {
    use proptest::prelude::*;
    use proptest::sample::select;
    let method = select(vec![
        "GET", "POST", "PUT", "DELETE", "HEAD", "OPTIONS", "PATCH",
    ]);
    let path = (
        select(vec![
            "/",
            "/index.html",
            "/api/next",
            "/api/next?annotator=",
            "/api/answer",
            "/api/image/",
            "/api/image/1/left.png",
            "/api/status",
            "/export.csv",
            "/export.json?key=",
            "/nope",
            "//",
        ]),
        prop_oneof![
            2 => Just(String::new()),
            1 => Just("alice".to_owned()),
            2 => "[A-Za-z0-9/?=&._~+%-]{0,40}",
        ],
    )
        .prop_map(|(p, tail)| format!("{p}{tail}"));
    let value = prop_oneof![
        "[ -~]{0,40}",
        Just("{alice}".to_owned()),
        Just("{origin}".to_owned()),
        Just("application/json".to_owned()),
        Just("cross-site".to_owned()),
    ];
    let name = select(vec![
        "Host",
        "Origin",
        "Content-Type",
        "Cookie",
        "X-Huge-Token",
        "X-Huge-Operator-Key",
        "Authorization",
        "Sec-Fetch-Site",
        "Accept",
        "X-Anything",
    ]);
    // Often what the page sends, then arbitrary extras.
    let headers = (
        any::<bool>(),
        proptest::collection::vec((name, value), 0..5),
    )
        .prop_map(|(browser, extra)| {
            let mut headers = Vec::new();
            if browser {
                headers.push(("Content-Type", "application/json".to_owned()));
                headers.push(("Cookie", "{alice}".to_owned()));
            }
            headers.extend(extra);
            headers
        });
    let answer = (
        prop_oneof![
            3 => (30u64..40).prop_map(|n| json!(n)),
            1 => any::<u64>().prop_map(|n| json!(n)),
            1 => Just(json!("x"))
        ],
        prop_oneof![Just("alice".to_owned()), "[ -~]{0,70}"],
        prop_oneof![
            Just("left".to_owned()),
            Just("dont_know".to_owned()),
            Just("timed_out".to_owned()),
            "[a-z_]{0,10}"
        ],
    )
        .prop_map(|(id, who, what)| {
            json!({"query_id": id, "annotator": who, "answer": what})
                .to_string()
                .into_bytes()
        });
    let body = prop_oneof![
        1 => Just(Vec::new()),
        1 => proptest::collection::vec(any::<u8>(), 0..300),
        3 => answer,
    ];
    // Often the page's own two calls, so that answers get stored and questions handed out.
    let call = prop_oneof![
        2 => Just(("POST", "/api/answer".to_owned())),
        1 => Just(("GET", "/api/next?annotator=alice".to_owned())),
        4 => (method, path),
    ];
    (call, headers, body).prop_map(|((method, path), headers, body)| AnyRequest {
        method,
        path,
        headers,
        body,
    })
}

#[test]
fn arbitrary_requests_never_panic_the_server_nor_get_a_5xx() {
    use proptest::test_runner::{Config, TestCaseError, TestRunner};
    let f = start(|_| {});
    let addr = f.labeller.addr();
    for id in 30..40 {
        f.handle.push(query(id));
    }
    next_question(addr, "alice");
    let alice = cookie_of(addr, "alice").unwrap();
    let origin = format!("http://{addr}");
    let mut runner = TestRunner::new(Config {
        cases: 300,
        failure_persistence: None,
        ..Config::default()
    });
    runner
        .run(&arbitrary_request(), |r| {
            let headers: Vec<(&str, String)> = r
                .headers
                .iter()
                .map(|(k, v)| {
                    (
                        *k,
                        v.replace("{alice}", &alice).replace("{origin}", &origin),
                    )
                })
                .collect();
            let headers: Vec<(&str, &str)> =
                headers.iter().map(|(k, v)| (*k, v.as_str())).collect();
            let reply = request(addr, r.method, &r.path, &headers, &r.body);
            if reply.status >= 500 {
                return Err(TestCaseError::fail(format!(
                    "{} {}: {}",
                    reply.status,
                    r.path,
                    String::from_utf8_lossy(&reply.body)
                )));
            }
            if reply.status >= 400 && r.method != "HEAD" {
                let body: Value = serde_json::from_slice(&reply.body).map_err(|_| {
                    TestCaseError::fail(format!(
                        "{} {} {}: not JSON: {:?}",
                        r.method,
                        r.path,
                        reply.status,
                        String::from_utf8_lossy(&reply.body)
                    ))
                })?;
                if body["error"].as_str().is_none_or(|e| e.is_empty()) {
                    return Err(TestCaseError::fail(format!("no error message: {body}")));
                }
            }
            Ok(())
        })
        .unwrap();
    let (status, _) = get(addr, "/api/status");
    assert_eq!(status, 200, "the labeller still answers");
    // Whatever got through was stored before it was published, and published once.
    let rows = Store::open(&f.db).unwrap().all().unwrap();
    let stored = rows.iter().filter(|r| r.published).count();
    let mut published: Vec<u64> = wait_published(&f.handle, stored)
        .iter()
        .map(|l| l.query.id)
        .collect();
    std::thread::sleep(Duration::from_millis(100));
    assert_eq!(published.len(), rows.iter().filter(|r| r.published).count());
    published.sort_unstable();
    published.dedup();
    assert_eq!(published.len(), rows.iter().filter(|r| r.published).count());
}

#[test]
fn no_other_site_may_frame_the_page_and_nothing_is_sniffed_or_cached() {
    let f = start(|_| {});
    let addr = f.labeller.addr();
    let key = f.labeller.operator_key().to_owned();
    for path in [
        "/".to_owned(),
        "/api/status".to_owned(),
        "/nope".to_owned(),
        format!("/export.csv?key={key}"),
    ] {
        let r = request(addr, "GET", &path, &[], b"");
        assert_eq!(r.header("x-frame-options"), Some("DENY"), "{path}");
        assert!(
            r.header("content-security-policy")
                .is_some_and(|c| c.contains("frame-ancestors 'none'")),
            "{path}"
        );
        assert_eq!(
            r.header("x-content-type-options"),
            Some("nosniff"),
            "{path}"
        );
        assert_eq!(r.header("referrer-policy"), Some("no-referrer"), "{path}");
        assert_eq!(r.header("cache-control"), Some("no-store"), "{path}");
    }
    // Refusals too.
    let r = request(addr, "GET", "/", &[("Host", "evil.example.com")], b"");
    assert_eq!(r.header("x-frame-options"), Some("DENY"));
}
