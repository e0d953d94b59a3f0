//! Ports between real processes. A test starts this very test binary again as its peer, with
//! `HUGE_IPC_TEST_CHILD` naming the peer's role (see `child_roles_run_only_when_a_test_starts_this_binary_as_a_peer`).
//!
//! Every child ends by itself: each of its waits has a timeout, a watchdog exits it after
//! `CHILD_DEADLINE`, it exits when its stdin closes (so when the parent dies), and the parent
//! kills (SIGKILL) and reaps it if a test fails.

use std::io::{BufRead, BufReader, Read, Write};
use std::process::{Child, ChildStdin, Command, ExitStatus, Stdio};
use std::sync::mpsc::{self, Receiver};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use huge_ipc::{cleanup_stale, leftover_files, RunId, RunNode, Waiter};
use huge_protocol::{EpisodeKind, Model, Trajectory};

const CHILD_ENV: &str = "HUGE_IPC_TEST_CHILD";
const RUN_ENV: &str = "HUGE_IPC_TEST_RUN";
const CHILD_DEADLINE: Duration = Duration::from_secs(40);
const STEP: Duration = Duration::from_secs(20);
/// Messages a child prints for its parent start with this; other output is just echoed.
const TAG: &str = "HUGE-IPC ";

// ---------------------------------------------------------------------------------------------
// Shared by parents and children

fn run_for(test: &str) -> RunId {
    RunId::new(&format!("{test}-{}", std::process::id())).unwrap()
}

/// A deterministic trajectory: every float tells which episode and which position it is.
fn sample_trajectory(
    episode: u64,
    obs_dim: usize,
    action_dim: usize,
    goal_dim: usize,
    len: usize,
) -> Trajectory {
    let mut t = Trajectory::with_capacity(obs_dim, action_dim, goal_dim, len);
    t.worker = 3;
    t.episode = episode;
    t.kind = EpisodeKind::Explore;
    t.policy_version = 11;
    t.selector_version = 12;
    let base = episode as f32 * 1000.0;
    for (i, g) in t.commanded_goal.iter_mut().enumerate() {
        *g = -(base + i as f32);
    }
    t.states
        .extend((0..(len + 1) * obs_dim).map(|i| base + i as f32 * 0.25));
    t.actions
        .extend((0..len * action_dim).map(|i| base - i as f32 * 0.5));
    t
}

/// 2 goal floats, 1024 states of 14, 1023 actions of 2: exactly 16384 floats, 64 KiB.
fn trajectory_of_64_kib(episode: u64) -> Trajectory {
    let t = sample_trajectory(episode, 14, 2, 2, 1023);
    assert_eq!(
        t.commanded_goal.len() + t.states.len() + t.actions.len(),
        16384
    );
    t
}

fn weights_of(version: u64, n: usize) -> Vec<f32> {
    (0..n).map(|i| version as f32 + i as f32 * 1e-3).collect()
}

fn now_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap()
        .as_nanos() as u64
}

/// CPU time this process has used, all threads.
fn process_cpu_time() -> Duration {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes into the timespec we pass and reads nothing else.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut ts) };
    assert_eq!(rc, 0);
    Duration::new(ts.tv_sec as u64, ts.tv_nsec as u32)
}

/// Removes whatever a test's run left, when the test ends (declare it before the nodes).
struct RunGuard(RunId);

impl Drop for RunGuard {
    fn drop(&mut self) {
        let _ = cleanup_stale(&self.0);
    }
}

// ---------------------------------------------------------------------------------------------
// Parent side: a peer process

struct Peer {
    role: String,
    child: Option<Child>,
    stdin: Option<ChildStdin>,
    lines: Receiver<String>,
}

impl Peer {
    fn spawn(role: &str, run: &RunId) -> Peer {
        let mut child = Command::new(std::env::current_exe().unwrap())
            .args([
                "--exact",
                "child_roles_run_only_when_a_test_starts_this_binary_as_a_peer",
                "--nocapture",
                "--test-threads",
                "1",
            ])
            .env(CHILD_ENV, role)
            .env(RUN_ENV, run.as_str())
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap();
        let stdout = child.stdout.take().unwrap();
        let (tx, lines) = mpsc::channel();
        let who = role.to_string();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                // libtest may have begun the line ("test ... ") before the child's message.
                match line.find(TAG) {
                    Some(at) => {
                        if tx.send(line[at + TAG.len()..].to_string()).is_err() {
                            break;
                        }
                    }
                    None => eprintln!("[{who}] {line}"),
                }
            }
        });
        Peer {
            role: role.to_string(),
            stdin: child.stdin.take(),
            child: Some(child),
            lines,
        }
    }

    /// Waits for the child's next message, which must be `key ...`, and returns the rest of it.
    fn expect(&self, key: &str, timeout: Duration) -> String {
        let line = self
            .lines
            .recv_timeout(timeout)
            .unwrap_or_else(|e| panic!("{}: no {key:?} line within {timeout:?} ({e})", self.role));
        match line.split_once(' ').unwrap_or((&line, "")) {
            (k, rest) if k == key => rest.to_string(),
            _ => panic!("{}: expected {key:?}, got {line:?}", self.role),
        }
    }

    /// Tells the child to finish (it exits when its stdin closes).
    fn close_stdin(&mut self) {
        self.stdin.take();
    }

    fn wait(&mut self, timeout: Duration) -> ExitStatus {
        let child = self.child.as_mut().expect("child already reaped");
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(status) = child.try_wait().unwrap() {
                self.child = None;
                return status;
            }
            assert!(
                Instant::now() < deadline,
                "{}: did not exit within {timeout:?}",
                self.role
            );
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    fn finish(&mut self) {
        self.close_stdin();
        let status = self.wait(STEP);
        assert!(status.success(), "{} exited with {status}", self.role);
    }

    /// SIGKILL, then reap (a zombie would still count as alive to iceoryx2).
    fn kill(&mut self) {
        if let Some(mut child) = self.child.take() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

impl Drop for Peer {
    fn drop(&mut self) {
        self.kill();
    }
}

// ---------------------------------------------------------------------------------------------
// Child side: the roles

#[test]
fn child_roles_run_only_when_a_test_starts_this_binary_as_a_peer() {
    let Ok(role) = std::env::var(CHILD_ENV) else {
        return;
    };
    std::thread::spawn(|| {
        std::thread::sleep(CHILD_DEADLINE);
        eprintln!("child watchdog: deadline passed, exiting");
        std::process::exit(3);
    });
    let run = RunId::new(&std::env::var(RUN_ENV).unwrap()).unwrap();
    match role.as_str() {
        "publish-one" => publish_one(&run),
        "publish-many" => publish_many(&run),
        "publish-forty-on-go" => publish_forty_on_go(&run),
        "late-weights" => read_late_weights(&run),
        "wait-and-measure" => wait_and_measure(&run),
        "hold-until-killed" => hold_until_killed(&run),
        "subscribe-then-exit" => subscribe_then_exit(&run),
        other => panic!("unknown child role {other}"),
    }
}

fn say(key: &str, value: impl std::fmt::Display) {
    let mut out = std::io::stdout().lock();
    writeln!(out, "{TAG}{key} {value}").unwrap();
    out.flush().unwrap();
}

fn wait_for_stdin_to_close() {
    let _ = std::io::stdin().read_to_end(&mut Vec::new());
}

fn wait_for_consumers(consumers: impl Fn() -> usize) {
    let deadline = Instant::now() + STEP;
    while consumers() == 0 {
        assert!(Instant::now() < deadline, "no consumer connected");
        std::thread::sleep(Duration::from_millis(1));
    }
}

fn publish_one(run: &RunId) {
    let node = RunNode::join(run, "rollout-0").unwrap();
    let publisher = node.trajectory_publisher(64).unwrap();
    wait_for_consumers(|| publisher.consumers());
    publisher
        .publish(&sample_trajectory(7, 3, 2, 2, 5))
        .unwrap();
    say("sent", 7);
    wait_for_stdin_to_close();
}

fn publish_many(run: &RunId) {
    let node = RunNode::join(run, "rollout-0").unwrap();
    let publisher = node.trajectory_publisher(1024).unwrap();
    wait_for_consumers(|| publisher.consumers());
    for episode in 0..1000 {
        publisher
            .publish(&sample_trajectory(episode, 4, 1, 2, 50))
            .unwrap();
    }
    let s = publisher.stats();
    say(
        "stats",
        format!("{} {} {}", s.sent, s.waited, s.undelivered),
    );
    // Exit at once: the consumer still has queued trajectories to read from a gone publisher.
}

fn publish_forty_on_go(run: &RunId) {
    let node = RunNode::join(run, "rollout-1").unwrap();
    let publisher = node.trajectory_publisher(1024).unwrap();
    say("ready", "");
    let mut go = String::new();
    std::io::stdin().read_line(&mut go).unwrap();
    assert_eq!(go.trim(), "go");
    for episode in 0..40 {
        publisher
            .publish(&sample_trajectory(episode, 4, 1, 2, 50))
            .unwrap();
    }
    let s = publisher.stats();
    say(
        "stats",
        format!("{} {} {}", s.sent, s.waited, s.undelivered),
    );
    wait_for_stdin_to_close();
}

fn read_late_weights(run: &RunId) {
    let node = RunNode::join(run, "rollout-0").unwrap();
    let weights = node.weight_subscriber(Model::Policy).unwrap();
    let waiter = Waiter::new().unwrap();
    say("ready", "");
    let deadline = Instant::now() + STEP;
    while Instant::now() < deadline {
        waiter
            .wait(&[&weights], Duration::from_millis(100))
            .unwrap();
        if let Some(view) = weights.receive_latest().unwrap() {
            assert_eq!(view.model(), Model::Policy);
            assert_eq!(view.weights(), &weights_of(view.version(), 100_000)[..]);
            say("got", view.version());
            return;
        }
    }
    panic!("no weight snapshot arrived");
}

fn wait_and_measure(run: &RunId) {
    let node = RunNode::join(run, "learner").unwrap();
    let trajectories = node.trajectory_subscriber().unwrap();
    let waiter = Waiter::new().unwrap();
    say("ready", "");
    let (cpu_before, wall_before) = (process_cpu_time(), Instant::now());
    let wake = waiter.wait(&[&trajectories], STEP).unwrap();
    let (idle_cpu, idle_wall) = (process_cpu_time() - cpu_before, wall_before.elapsed());
    assert!(wake.is_ready(0), "woke without a trajectory");
    let mut latencies_us = Vec::new();
    while latencies_us.len() < 51 {
        while let Some(view) = trajectories.receive().unwrap() {
            // The parent put its clock at publish time into policy_version.
            latencies_us.push(now_ns().saturating_sub(view.policy_version()) / 1000);
            assert_eq!(view.states().len(), 1024 * 14);
        }
        if latencies_us.len() < 51 {
            waiter.wait(&[&trajectories], STEP).unwrap();
        }
    }
    say(
        "idle",
        format!("{} {}", idle_cpu.as_micros(), idle_wall.as_millis()),
    );
    let list: Vec<String> = latencies_us.iter().map(|l| l.to_string()).collect();
    say("latencies", list.join(","));
}

fn hold_until_killed(run: &RunId) {
    let node = RunNode::join(run, "rollout-0").unwrap();
    let _trajectories = node.trajectory_publisher(1024).unwrap();
    let weights = node.weight_publisher(Model::Policy, 1000).unwrap();
    weights.publish_weights(1, &weights_of(1, 1000)).unwrap();
    let _labels = node.label_subscriber().unwrap();
    let _queries = node.query_publisher().unwrap();
    say("ready", "");
    wait_for_stdin_to_close();
}

fn subscribe_then_exit(run: &RunId) {
    let node = RunNode::join(run, "learner").unwrap();
    let _trajectories = node.trajectory_subscriber().unwrap();
    let _weights = node.weight_subscriber(Model::Policy).unwrap();
    say("ready", "");
    wait_for_stdin_to_close();
}

// ---------------------------------------------------------------------------------------------
// The tests

#[test]
fn a_trajectory_published_by_one_process_arrives_intact_in_another() {
    let run = run_for("intact");
    let _guard = RunGuard(run.clone());
    let node = RunNode::join(&run, "learner").unwrap();
    let trajectories = node.trajectory_subscriber().unwrap();
    let waiter = Waiter::new().unwrap();
    let mut peer = Peer::spawn("publish-one", &run);
    assert_eq!(peer.expect("sent", STEP), "7");

    let deadline = Instant::now() + STEP;
    let view = loop {
        if let Some(view) = trajectories.receive().unwrap() {
            break view;
        }
        assert!(Instant::now() < deadline, "nothing arrived");
        waiter
            .wait(&[&trajectories], Duration::from_millis(100))
            .unwrap();
    };
    let expected = sample_trajectory(7, 3, 2, 2, 5);
    assert_eq!(view.len(), 5);
    assert_eq!(view.state(2), expected.state(2));
    assert_eq!(view.action(4), expected.action(4));
    assert_eq!(view.final_state(), expected.final_state());
    assert_eq!(view.to_owned(), expected);
    drop(view);
    assert_eq!(trajectories.stats().received, 1);
    peer.finish();
}

#[test]
fn a_thousand_trajectories_arrive_in_order_none_lost_or_duplicated_while_the_consumer_is_slower() {
    let run = run_for("thousand");
    let _guard = RunGuard(run.clone());
    let node = RunNode::join(&run, "learner").unwrap();
    let trajectories = node.trajectory_subscriber().unwrap();
    let waiter = Waiter::new().unwrap();
    let mut peer = Peer::spawn("publish-many", &run);

    let mut episodes = Vec::new();
    let deadline = Instant::now() + STEP;
    while episodes.len() < 1000 {
        assert!(Instant::now() < deadline, "only {} arrived", episodes.len());
        while let Some(view) = trajectories.receive().unwrap() {
            let expected = sample_trajectory(view.episode(), 4, 1, 2, 50);
            assert_eq!(view.states(), &expected.states[..]);
            episodes.push(view.episode());
            // A consumer slower than the producer.
            std::thread::sleep(Duration::from_micros(300));
        }
        waiter
            .wait(&[&trajectories], Duration::from_millis(100))
            .unwrap();
    }
    assert_eq!(episodes, (0..1000).collect::<Vec<u64>>());
    let stats = peer.expect("stats", STEP);
    let [sent, waited, undelivered]: [u64; 3] = stats
        .split(' ')
        .map(|v| v.parse().unwrap())
        .collect::<Vec<_>>()
        .try_into()
        .unwrap();
    eprintln!("producer: sent {sent}, waited {waited}, undelivered {undelivered}");
    assert_eq!((sent, undelivered), (1000, 0));
    assert!(
        waited > 0,
        "the producer never had to wait: back-pressure untested"
    );
    assert!(peer.wait(STEP).success());
    // Nothing more, and nothing twice.
    assert!(trajectories.receive().unwrap().is_none());
    let received = trajectories.stats();
    eprintln!("consumer: {received:?}");
    assert_eq!((received.received, received.refused), (1000, 0));
}

#[test]
fn consumers_busy_when_a_new_producer_appears_still_get_every_trajectory_once() {
    let run = run_for("busy");
    let _guard = RunGuard(run.clone());
    let node = RunNode::join(&run, "learner").unwrap();
    // Subscribed before the producer exists: iceoryx2 connects it to that producer only at its
    // next receive, and until then drops what does not fit in its queue.
    let late = node.trajectory_subscriber().unwrap();
    let mut peer = Peer::spawn("publish-forty-on-go", &run);
    peer.expect("ready", STEP);
    // Subscribed after: connected at once.
    let prompt = node.trajectory_subscriber().unwrap();
    let stdin = peer.stdin.as_mut().unwrap();
    writeln!(stdin, "go").unwrap();
    stdin.flush().unwrap();
    std::thread::sleep(Duration::from_millis(300)); // busy: neither subscriber receives

    let waiter = Waiter::new().unwrap();
    let (mut from_late, mut from_prompt) = (Vec::new(), Vec::new());
    let deadline = Instant::now() + STEP;
    while from_late.len() < 40 || from_prompt.len() < 40 {
        assert!(
            Instant::now() < deadline,
            "{} and {} arrived",
            from_late.len(),
            from_prompt.len()
        );
        while let Some(view) = late.receive().unwrap() {
            from_late.push(view.episode());
        }
        while let Some(view) = prompt.receive().unwrap() {
            from_prompt.push(view.episode());
        }
        waiter
            .wait(&[&late, &prompt], Duration::from_millis(100))
            .unwrap();
    }
    let all: Vec<u64> = (0..40).collect();
    assert_eq!(from_late, all);
    assert_eq!(from_prompt, all);
    let stats = peer.expect("stats", STEP);
    eprintln!(
        "producer (sent waited undelivered): {stats}; late consumer {:?}; prompt consumer {:?}",
        late.stats(),
        prompt.stats()
    );
    assert!(stats.starts_with("40 ") && stats.ends_with(" 0"), "{stats}");
    peer.finish();
}

#[test]
fn a_late_joining_subscriber_receives_the_latest_weight_snapshot() {
    let run = run_for("late");
    let _guard = RunGuard(run.clone());
    let node = RunNode::join(&run, "learner").unwrap();
    let weights = node.weight_publisher(Model::Policy, 100_000).unwrap();
    for version in 1..=3 {
        weights
            .publish_weights(version, &weights_of(version, 100_000))
            .unwrap();
    }
    let mut peer = Peer::spawn("late-weights", &run);
    peer.expect("ready", STEP);
    // What a publisher's idle loop does on each heartbeat.
    let deadline = Instant::now() + STEP;
    let got = loop {
        weights.offer_to_late_joiners().unwrap();
        if let Ok(line) = peer.lines.recv_timeout(Duration::from_millis(5)) {
            break line;
        }
        assert!(Instant::now() < deadline, "the late joiner got nothing");
    };
    assert_eq!(got, "got 3");
    assert!(peer.wait(STEP).success());
}

#[test]
fn a_waiting_consumer_wakes_within_a_few_ms_of_a_publish_and_does_not_spin() {
    let run = run_for("wake");
    let _guard = RunGuard(run.clone());
    let node = RunNode::join(&run, "rollout-0").unwrap();
    let publisher = node.trajectory_publisher(16384).unwrap();
    let mut peer = Peer::spawn("wait-and-measure", &run);
    peer.expect("ready", STEP);
    wait_for_consumers(|| publisher.consumers());

    std::thread::sleep(Duration::from_secs(1)); // the consumer idles
    for episode in 0..51 {
        let mut t = trajectory_of_64_kib(episode);
        t.policy_version = now_ns();
        publisher.publish(&t).unwrap();
        std::thread::sleep(Duration::from_millis(20));
    }

    let idle = peer.expect("idle", STEP);
    let (cpu_us, wall_ms) = idle.split_once(' ').unwrap();
    let (cpu_us, wall_ms): (u64, u64) = (cpu_us.parse().unwrap(), wall_ms.parse().unwrap());
    let mut latencies: Vec<u64> = peer
        .expect("latencies", STEP)
        .split(',')
        .map(|v| v.parse().unwrap())
        .collect();
    latencies.sort();
    let (p50, p90, max) = (
        latencies[latencies.len() / 2],
        latencies[latencies.len() * 9 / 10],
        latencies[latencies.len() - 1],
    );
    eprintln!(
        "waiting consumer: {cpu_us} us of CPU over {wall_ms} ms idle; \
         64 KiB trajectory publish-to-receive latency (rough, wall clocks of two processes): \
         p50 {p50} us, p90 {p90} us, max {max} us over {} trajectories",
        latencies.len()
    );
    assert!(wall_ms >= 900, "the consumer did not idle ({wall_ms} ms)");
    assert!(cpu_us < 20_000, "the idle consumer used {cpu_us} us of CPU");
    assert!(p50 < 5_000, "median wake-up latency {p50} us");
    assert!(peer.wait(STEP).success());
}

#[test]
fn after_both_processes_end_one_killed_with_sigkill_cleanup_leaves_no_files_of_the_run() {
    let run = run_for("killed");
    let _guard = RunGuard(run.clone());
    let mut victim = Peer::spawn("hold-until-killed", &run);
    victim.expect("ready", STEP);
    let mut survivor = Peer::spawn("subscribe-then-exit", &run);
    survivor.expect("ready", STEP);

    survivor.finish();
    victim.kill();
    let left = leftover_files(&run);
    assert!(
        left.iter().any(|p| p.starts_with("/dev/shm")),
        "the killed process should have left shared memory behind: {left:?}"
    );

    let report = cleanup_stale(&run).unwrap();
    assert_eq!(report.removed_dead_nodes, 1, "{report:?}");
    assert_eq!(report.alive_nodes, 0, "{report:?}");
    assert!(report.failures.is_empty(), "{report:?}");
    let left = leftover_files(&run);
    assert!(left.is_empty(), "left behind: {left:#?}");
}
