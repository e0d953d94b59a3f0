//! The web labeller against a real multi-process job: people's labels (a scripted annotator
//! over HTTP, and a real headless browser) reach the goal-selector trainer and the label
//! database exactly once.

mod common;

use common::*;
use serde_json::{json, Value};
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// A multi-process run whose labels come from people (nobody answers until someone attaches).
fn start_people_run(dir: &Path, extra: &[&str]) -> KillOnDrop {
    let mut sets = vec![
        "pipeline.labels=\"people\"",
        "run.timesteps=1000000",
        "run.stop_on_success=false",
        "pipeline.query_timeout_s=20",
    ];
    sets.extend_from_slice(extra);
    start_run(dir, &sets)
}

/// `huge label --web` on a free port; returns the child and the URL it printed.
fn start_web_labeller(dir: &Path, extra: &[&str]) -> (KillOnDrop, String) {
    wait_until(Duration::from_secs(60), "the run's id", || {
        dir.join("control/run_id").exists()
    });
    let mut child = Command::new(env!("CARGO_BIN_EXE_huge"))
        .args(["label", "--web", "--run"])
        .arg(dir)
        .args(["--bind", "127.0.0.1:0"])
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    assert!(line.starts_with("http://127.0.0.1:"), "printed {line:?}");
    (KillOnDrop::new(child), line.trim().to_owned())
}

/// `huge annotate` as "bot": answers the web labeller at `url` by the oracle.
fn start_scripted_annotator(dir: &Path, url: &str) -> KillOnDrop {
    KillOnDrop::new(
        Command::new(env!("CARGO_BIN_EXE_huge"))
            .args(["annotate", "--run"])
            .arg(dir)
            .args(["--url", url, "--name", "bot"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    )
}

/// Every row of the run's label database.
fn label_rows(dir: &Path) -> Vec<huge_web::StoredLabel> {
    huge_web::Store::open(&dir.join("labels.sqlite"))
        .unwrap()
        .all()
        .unwrap()
}

/// The end of a labelled run: the annotators stop first, so that every answer they gave can
/// reach the selector; then the run is stopped as a user would (Ctrl-C).
fn stop_run(run: KillOnDrop, web: KillOnDrop) -> String {
    std::thread::sleep(Duration::from_secs(1));
    interrupt(run.id());
    let (ok, out) = wait_with_timeout(run, Duration::from_secs(60));
    assert!(ok, "{out}");
    let (ok, web_out) = wait_with_timeout(web, Duration::from_secs(20));
    assert!(ok, "the web labeller did not stop cleanly: {web_out}");
    out
}

/// The database and the selector agree: each published answer reached it exactly once.
fn assert_labels_reached_the_selector_once(dir: &Path) -> Vec<huge_web::StoredLabel> {
    let rows = label_rows(dir);
    let published: Vec<&huge_web::StoredLabel> = rows.iter().filter(|r| r.published).collect();
    let mut ids: Vec<u64> = published.iter().map(|r| r.query_id).collect();
    ids.sort_unstable();
    ids.dedup();
    assert_eq!(ids.len(), published.len(), "a question was published twice");
    let answered = published.iter().filter(|r| r.answer != "timed_out").count() as u64;
    assert_eq!(
        counter(dir, "selector", "labels"),
        answered,
        "the selector's labels differ from the database's published answers: {:?}",
        status(dir, "selector")
    );
    assert_eq!(counter(dir, "selector", "unknown_labels"), 0);
    rows
}

#[test]
fn every_answer_a_scripted_annotator_gives_through_http_reaches_the_selector_once() {
    let (_t, dir) = tempdir();
    let run = start_people_run(&dir, &[]);
    let (web, url) = start_web_labeller(&dir, &[]);
    let mut annotator = start_scripted_annotator(&dir, &url);
    wait_until(Duration::from_secs(120), "60 labels", || {
        dir.join("status/selector.json").exists() && counter(&dir, "selector", "labels") >= 60
    });
    let _ = annotator.kill();
    let _ = annotator.wait();
    stop_run(run, web);
    let rows = assert_labels_reached_the_selector_once(&dir);
    let bot: Vec<_> = rows
        .iter()
        .filter(|r| r.annotator.as_deref() == Some("bot"))
        .collect();
    assert!(bot.len() >= 60);
    assert!(
        bot.iter()
            .all(|r| r.answer == "dont_know" || r.oracle_agrees == Some(true)),
        "the scripted annotator answers by the oracle"
    );
    assert!(huge_ipc::leftover_files(&run_id(&dir)).is_empty());
}

/// A minimal W3C WebDriver client (the protocol is JSON over HTTP) for chromedriver.
struct Browser {
    base: String,
    agent: ureq::Agent,
    driver: Child,
    _profile: tempfile::TempDir,
}

const ELEMENT: &str = "element-6066-11e4-a52e-4f735466cecf";

impl Browser {
    /// Starts chromedriver and a headless Chromium, or says why it cannot.
    fn start() -> Option<Browser> {
        let chromium =
            std::env::var("HUGE_CHROMIUM").unwrap_or_else(|_| "/usr/bin/chromium".into());
        let driver_bin =
            std::env::var("HUGE_CHROMEDRIVER").unwrap_or_else(|_| "chromedriver".into());
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let driver = Command::new(&driver_bin)
            .arg(format!("--port={port}"))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn();
        let missing = !Path::new(&chromium).exists() || driver.is_err();
        if missing {
            let why = format!(
                "no headless browser: needs {chromium} and {driver_bin} (Debian: apt-get install chromium chromium-driver)"
            );
            assert!(std::env::var("HUGE_REQUIRE_BROWSER").is_err(), "{why}");
            eprintln!("SKIPPED: {why}");
            return None;
        }
        let agent: ureq::Agent = ureq::Agent::config_builder()
            .http_status_as_error(false)
            .timeout_global(Some(Duration::from_secs(60)))
            .build()
            .into();
        let mut browser = Browser {
            base: format!("http://127.0.0.1:{port}"),
            agent,
            driver: driver.unwrap(),
            _profile: tempfile::tempdir().unwrap(),
        };
        wait_until(Duration::from_secs(20), "chromedriver", || {
            browser
                .agent
                .get(format!("{}/status", browser.base))
                .call()
                .is_ok()
        });
        let profile = browser._profile.path().to_owned();
        let caps = json!({"capabilities": {"alwaysMatch": {
            "browserName": "chrome",
            "goog:chromeOptions": {
                "binary": chromium,
                "args": ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                         "--no-first-run", "--disable-background-networking",
                         "--disable-component-update", "--disable-sync",
                         "--window-size=1100,900",
                         format!("--user-data-dir={}", profile.display())]
            }
        }}});
        let session = browser.call("POST", "/session", Some(caps));
        browser.base = format!(
            "{}/session/{}",
            browser.base,
            session["sessionId"].as_str().expect("a session id")
        );
        Some(browser)
    }

    fn call(&mut self, method: &str, path: &str, body: Option<Value>) -> Value {
        let url = format!("{}{path}", self.base);
        let mut response = match method {
            "GET" => self.agent.get(&url).call(),
            "DELETE" => self.agent.delete(&url).call(),
            _ => self.agent.post(&url).send_json(body.unwrap_or(json!({}))),
        }
        .unwrap_or_else(|e| panic!("{method} {url}: {e}"));
        let status = response.status().as_u16();
        let v: Value = response.body_mut().read_json().unwrap();
        assert_eq!(status, 200, "{method} {path}: {v}");
        v["value"].clone()
    }

    fn open(&mut self, url: &str) {
        self.call("POST", "/url", Some(json!({"url": url})));
    }

    fn script(&mut self, js: &str) -> Value {
        self.call(
            "POST",
            "/execute/sync",
            Some(json!({"script": js, "args": []})),
        )
    }

    fn click(&mut self, css: &str) {
        let e = self.call(
            "POST",
            "/element",
            Some(json!({"using": "css selector", "value": css})),
        );
        let id = e[ELEMENT].as_str().unwrap().to_owned();
        self.call("POST", &format!("/element/{id}/click"), None);
    }

    /// Presses one key (a WebDriver key code such as "\u{E012}", the left arrow).
    fn press(&mut self, key: &str) {
        let actions = json!({"actions": [{"type": "key", "id": "keyboard", "actions": [
            {"type": "keyDown", "value": key}, {"type": "keyUp", "value": key}]}]});
        self.call("POST", "/actions", Some(actions));
    }

    /// Waits until a question is shown with its buttons enabled; returns its id.
    fn wait_for_question(&mut self, not: Option<u64>) -> u64 {
        let deadline = Instant::now() + Duration::from_secs(60);
        loop {
            let v = self.script(
                "const b = document.getElementById('b-left'); \
                 return (!document.getElementById('work').hidden && b && !b.disabled && current) \
                        ? current.id : null;",
            );
            if let Some(id) = v.as_u64() {
                if Some(id) != not {
                    return id;
                }
            }
            assert!(
                Instant::now() < deadline,
                "no question appeared on the page"
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    fn screenshot(&mut self, path: &Path) {
        use base64::Engine;
        let v = self.call("GET", "/screenshot", None);
        let png = base64::engine::general_purpose::STANDARD
            .decode(v.as_str().unwrap())
            .unwrap();
        std::fs::write(path, png).unwrap();
    }
}

impl Drop for Browser {
    fn drop(&mut self) {
        if self.base.contains("/session/") {
            let url = self.base.clone();
            let _ = self.agent.delete(&url).call();
        }
        let _ = self.driver.kill();
        let _ = self.driver.wait();
    }
}

#[test]
fn a_person_in_a_headless_browser_answers_by_click_and_by_key_and_lets_one_question_time_out() {
    let Some(mut browser) = Browser::start() else {
        return;
    };
    let (_t, dir) = tempdir();
    let run = start_people_run(&dir, &[]);
    let (web, url) = start_web_labeller(&dir, &["--answer-s", "4"]);
    browser.open(&format!("{url}?annotator=browser"));
    let first = browser.wait_for_question(None);
    let title = browser.script("return document.getElementById('task').textContent;");
    assert!(
        !title.as_str().unwrap_or("").is_empty(),
        "the task's description is shown"
    );
    if let Ok(path) = std::env::var("HUGE_WEB_SCREENSHOT") {
        browser.screenshot(&PathBuf::from(path));
    }
    browser.click("#b-left");
    let second = browser.wait_for_question(Some(first));
    browser.press("\u{E014}"); // the right arrow
    let third = browser.wait_for_question(Some(second));
    // No answer: the countdown runs out, the batch ends, the page pauses.
    let deadline = Instant::now() + Duration::from_secs(15);
    while browser.script("return document.getElementById('pause').hidden;") == json!(true) {
        assert!(
            Instant::now() < deadline,
            "the countdown did not end the batch"
        );
        std::thread::sleep(Duration::from_millis(200));
    }
    let mine = browser.script("return document.getElementById('mine').textContent;");
    assert_eq!(mine, json!("2"), "the page counts the annotator's answers");
    drop(browser);
    stop_run(run, web);
    let rows = assert_labels_reached_the_selector_once(&dir);
    let by_browser: Vec<(u64, &str)> = rows
        .iter()
        .filter(|r| r.annotator.as_deref() == Some("browser"))
        .map(|r| (r.query_id, r.answer.as_str()))
        .collect();
    assert_eq!(
        by_browser,
        [(first, "left"), (second, "right"), (third, "timed_out")],
        "one row per answer, in order, with the timeout as its own kind"
    );
    assert_eq!(counter(&dir, "selector", "labels"), 2);
}

fn stored_preferences(dir: &Path) -> usize {
    label_rows(dir)
        .iter()
        .filter(|r| r.published && (r.answer == "left" || r.answer == "right"))
        .count()
}

#[test]
fn a_selector_killed_mid_run_comes_back_with_every_stored_label() {
    let (_t, dir) = tempdir();
    let run = start_people_run(&dir, &[]);
    let (web, url) = start_web_labeller(&dir, &[]);
    let mut annotator = start_scripted_annotator(&dir, &url);
    wait_until(Duration::from_secs(120), "40 labels", || {
        dir.join("status/selector.json").exists() && counter(&dir, "selector", "labels") >= 40
    });
    let pid = status(&dir, "selector").header.pid;
    kill9(pid);
    let stored_at_kill = stored_preferences(&dir);
    // The new incarnation's first heartbeat comes before it reads the database.
    wait_until(Duration::from_secs(60), "the selector's restart", || {
        let s = status(&dir, "selector");
        s.header.pid != pid
            && s.header.incarnation >= 1
            && field(&s, "recovered_labels").is_some_and(|n| n > 0.0)
    });
    let recovered = counter(&dir, "selector", "recovered_labels");
    assert!(
        recovered as usize >= stored_at_kill && stored_at_kill >= 30,
        "the restarted selector took {recovered} preferences from the database, \
         which held {stored_at_kill} when the first one was killed"
    );
    // Labelling goes on with the new incarnation; then everyone stops.
    let more = counter(&dir, "selector", "labels") + 20;
    wait_until(Duration::from_secs(120), "20 more labels", || {
        counter(&dir, "selector", "labels") >= more
    });
    let _ = annotator.kill();
    let _ = annotator.wait();
    std::thread::sleep(Duration::from_millis(500));
    let stored = stored_preferences(&dir);
    // The selector keeps every comparison it has (below its ring buffer's 1000 + 200).
    wait_until(
        Duration::from_secs(40),
        "the selector to hold every stored label",
        || counter(&dir, "selector", "comparisons") as usize >= stored,
    );
    stop_run(run, web);
    let held = counter(&dir, "selector", "comparisons") as usize;
    assert_eq!(
        held, stored,
        "each stored preference is one comparison, none twice"
    );
}

#[test]
fn recorded_labels_replay_into_a_new_run() {
    let (_t, dir) = tempdir();
    let old = dir.with_file_name("old-labels.sqlite");
    let store = huge_web::Store::open(&old).unwrap();
    // A published answer of an earlier run, as its web labeller stored it.
    let record = |query_id: u64, answer, annotator: &str| huge_web::LabelRecord {
        query_id,
        answer,
        annotator: Some(annotator.into()),
        response_s: Some(1.0),
        goal: vec![0.25, -0.2],
        left: vec![0.2, -0.2],
        right: vec![-0.3, 0.3],
        policy_version: 1,
        selector_version: 1,
        oracle: None,
        published: true,
        run_id: "an-earlier-run".into(),
    };
    for (i, answer) in [huge_protocol::Answer::Left, huge_protocol::Answer::Right]
        .into_iter()
        .cycle()
        .take(30)
        .enumerate()
    {
        store
            .insert(&record(i as u64 + 1, answer, "alice"))
            .unwrap();
    }
    // A don't-know and an unpublished (overlap) answer are not preferences to train on.
    let mut extra = record(99, huge_protocol::Answer::DontKnow, "bob");
    extra.response_s = None;
    store.insert(&extra).unwrap();
    extra.answer = huge_protocol::Answer::Left;
    extra.published = false;
    store.insert(&extra).unwrap();
    drop(store);
    let replay = format!("labels.replay_from=\"{}\"", old.display());
    let run = start_people_run(&dir, &[&replay]);
    wait_until(Duration::from_secs(60), "the selector to replay", || {
        dir.join("status/selector.json").exists()
            && counter(&dir, "selector", "replayed_labels") > 0
    });
    assert_eq!(counter(&dir, "selector", "replayed_labels"), 30);
    interrupt(run.id());
    let (ok, out) = wait_with_timeout(run, Duration::from_secs(60));
    assert!(ok, "{out}");
}

#[test]
fn the_web_labeller_leaves_when_the_jobs_supervisor_is_killed() {
    let (_t, dir) = tempdir();
    let mut run = start_people_run(&dir, &[]);
    let (web, _url) = start_web_labeller(&dir, &[]);
    wait_until(Duration::from_secs(60), "the supervisor's status", || {
        dir.join("status/supervisor.json").exists()
    });
    kill9(run.id());
    run.wait().unwrap();
    // No stop file will ever come; the labeller notices on a heartbeat and exits by itself.
    let (ok, out) = wait_with_timeout(web, Duration::from_secs(15));
    assert!(ok, "{out}");
}

/// A port free now (the kernel's pick), for a labeller that must come back on the same one.
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

#[test]
fn a_supervised_web_labeller_killed_mid_run_comes_back_on_its_address_and_labelling_goes_on() {
    let (_t, dir) = tempdir();
    let port = free_port();
    let bind = format!("pipeline.web.bind=\"127.0.0.1:{port}\"");
    let mut run = start_run(
        &dir,
        &[
            "pipeline.labels=\"web\"",
            &bind,
            "run.timesteps=1000000",
            "run.stop_on_success=false",
            "pipeline.query_timeout_s=20",
        ],
    );
    let url = format!("http://127.0.0.1:{port}/");
    wait_on_run(
        &mut run,
        &dir,
        Duration::from_secs(60),
        "the web labeller",
        || dir.join("status/web.json").exists() && field(&status(&dir, "web"), "port").is_some(),
    );
    let annotator_log = std::fs::File::create(dir.join("annotator.log")).unwrap();
    let mut annotator = KillOnDrop::new(
        Command::new(env!("CARGO_BIN_EXE_huge"))
            .args(["annotate", "--run"])
            .arg(&dir)
            .args(["--url", &url, "--name", "bot"])
            .stdout(Stdio::null())
            .stderr(annotator_log)
            .spawn()
            .unwrap(),
    );
    let annotator_said =
        |dir: &Path| std::fs::read_to_string(dir.join("annotator.log")).unwrap_or_default();
    wait_on_run(
        &mut run,
        &dir,
        Duration::from_secs(120),
        "20 labels",
        || {
            let labelling = annotator.try_wait().unwrap().is_none();
            assert!(labelling, "the annotator gave up: {}", annotator_said(&dir));
            dir.join("status/selector.json").exists() && counter(&dir, "selector", "labels") >= 20
        },
    );
    let pid = status(&dir, "web").header.pid;
    kill9(pid);
    wait_on_run(
        &mut run,
        &dir,
        Duration::from_secs(60),
        "the web labeller's restart",
        || {
            let s = status(&dir, "web");
            s.header.pid != pid && field(&s, "port") == Some(port as f64)
        },
    );
    assert!(!alive(pid));
    // The same annotator, which only retried its connection, labels on with the new process.
    let more = counter(&dir, "selector", "labels") + 20;
    wait_on_run(
        &mut run,
        &dir,
        Duration::from_secs(120),
        "20 more labels",
        || {
            let labelling = annotator.try_wait().unwrap().is_none();
            assert!(labelling, "the annotator gave up: {}", annotator_said(&dir));
            counter(&dir, "selector", "labels") >= more
        },
    );
    let _ = annotator.kill();
    let _ = annotator.wait();
    std::thread::sleep(Duration::from_secs(1));
    interrupt(run.id());
    let (ok, out) = wait_with_timeout(run, Duration::from_secs(60));
    assert!(ok, "{out}");
    assert!(out.contains(&format!("labelling page: {url}")), "{out}");
    let sup = huge_runtime::SupervisorStatus::read(&huge_runtime::RunDir::at(&dir)).unwrap();
    let web = sup.actors.iter().find(|a| a.name == "web").unwrap();
    assert!(web.restarts >= 1, "{sup:?}");
    // Every answer the two processes published reached the selector (the killed one's last
    // messages too: found in the database when their queries expired), and it counted none
    // that is not stored.
    let rows = label_rows(&dir);
    let answered = |published_only: bool| {
        rows.iter()
            .filter(|r| r.answer != "timed_out" && (r.published || !published_only))
            .count() as u64
    };
    let received = counter(&dir, "selector", "labels");
    assert!(
        answered(true) <= received && received <= answered(false),
        "the selector counted {received} answers; the database holds {} published, {} in all",
        answered(true),
        answered(false)
    );
    assert_eq!(counter(&dir, "selector", "unknown_labels"), 0);
    assert!(huge_ipc::leftover_files(&run_id(&dir)).is_empty());
}
