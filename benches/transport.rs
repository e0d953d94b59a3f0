//! Trajectory and weight hand-off between two threads over the project's iceoryx2 ports,
//! against the same data serialized with serde (bincode) over a Unix domain socket, in the
//! same run: `./huge bench --bench transport`. At the end it prints each ratio
//! (baseline median / iceoryx2 median) from criterion's estimates of this run.
//!
//! Payloads: a 64 KiB trajectory (a state trajectory), a 600 KiB one (the image case), and a
//! 3 MB weight snapshot (the paper's policy is 849k parameters = 3.4 MB). Every receiver blocks
//! in the kernel (a WaitSet for iceoryx2, `read` for the socket), as the actors do; nothing
//! spins. Groups:
//!
//! - `transport_one_way`: the sender stamps the send time into the message header, the
//!   receiver takes the clock when the message is in its hands (for the socket: read and
//!   deserialized) and sends the difference back; the bench reports those one-way times. One
//!   message in flight at a time, so this includes the receiver's wake-up.
//! - `transport_round_trip`: payload one way, a 16-byte label back.
//! - `transport_stream`: back-to-back trajectories, the receiver acknowledging every 8th: the
//!   time per message when wake-ups are shared (throughput; not for the weights, whose topic
//!   keeps only the newest snapshot).
//! - `transport_same_thread`: iceoryx2 only, publish then wait-and-receive on one thread: the
//!   hand-off's own cost (copy in, send, notify, take the notification, receive) without a
//!   context switch, the figure to hold against iceoryx2's busy-wait benchmark; beside it
//!   `iceoryx2_raw`, that benchmark's shape (a bare `[u8]` service: loan, write, send, receive)
//!   on the same bytes, in the same run.

mod common;

use criterion::{criterion_group, BenchmarkId, Criterion, Throughput};
use huge_ipc::{RunId, RunNode, Waiter, WakeSource};
use huge_protocol::{Answer, EpisodeKind, Label, Model, Query, Trajectory};
use serde::{Deserialize, Serialize};
use std::io::{Read, Write};
use std::os::unix::net::UnixStream;
use std::sync::mpsc;
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// Nanoseconds since a process-wide origin: both threads read the same monotonic clock.
fn now_ns() -> u64 {
    static ORIGIN: OnceLock<Instant> = OnceLock::new();
    ORIGIN.get_or_init(Instant::now).elapsed().as_nanos() as u64
}

/// What the receiver does with a message, carried in a header field (`policy_version` of a
/// trajectory; weights always get `ACK`).
const ACK: u64 = 1;
const SILENT: u64 = 0;
const STOP: u64 = 2;

/// A trajectory of `floats` payload floats (4-D states, 1-D actions).
fn trajectory(floats: usize) -> Trajectory {
    let len = floats / 5;
    let mut t = Trajectory::with_capacity(4, 1, 4, len);
    t.states.extend((0..(len + 1) * 4).map(|i| i as f32));
    t.actions.extend((0..len).map(|i| (i % 9) as f32));
    t.kind = EpisodeKind::Explore;
    t
}

/// Payload bytes of a trajectory (goal, states, actions), for criterion's throughput.
fn bytes_of(t: &Trajectory) -> usize {
    4 * (t.commanded_goal.len() + t.states.len() + t.actions.len())
}

/// The serialized baseline's message: the same fields, with serde. `episode` carries the send
/// stamp and `policy_version` the instruction, as in the iceoryx2 header.
#[derive(Serialize, Deserialize)]
struct WireTrajectory {
    worker: u32,
    episode: u64,
    policy_version: u64,
    selector_version: u64,
    obs_dim: usize,
    action_dim: usize,
    commanded_goal: Vec<f32>,
    states: Vec<f32>,
    actions: Vec<f32>,
}

/// The three ways of driving one transport, so that both transports run the same loops.
trait Link {
    /// Sends the payload stamped `stamp_ns`, with instruction `what`.
    fn send(&mut self, stamp_ns: u64, what: u64);
    /// Blocks until the receiver's answer arrives; returns the one-way time it measured.
    fn answer(&mut self) -> u64;
}

fn one_way(link: &mut impl Link, iters: u64) -> Duration {
    let mut total = 0;
    for _ in 0..iters {
        link.send(now_ns(), ACK);
        total += link.answer();
    }
    Duration::from_nanos(total)
}

fn round_trip(link: &mut impl Link, iters: u64) -> Duration {
    let start = Instant::now();
    for _ in 0..iters {
        link.send(now_ns(), ACK);
        link.answer();
    }
    start.elapsed()
}

/// Messages in flight in `stream`: half the trajectories topic's subscriber queue (16), so
/// that the publisher never meets a full queue. (A first version sent whole batches at once;
/// once in several runs it hung for 10 minutes with the queue full, the publisher in
/// iceoryx2's retry-until-delivered path; see BENCHMARKS.md.)
const IN_FLIGHT: u64 = 8;

fn stream(link: &mut impl Link, iters: u64) -> Duration {
    let start = Instant::now();
    for i in 0..iters {
        let ack = (i + 1) % IN_FLIGHT == 0 || i + 1 == iters;
        link.send(now_ns(), if ack { ACK } else { SILENT });
        if ack {
            link.answer();
        }
    }
    start.elapsed()
}

fn bench_link(
    c: &mut Criterion,
    transport: &str,
    payload: &str,
    bytes: usize,
    link: &mut impl Link,
    streams: bool,
) {
    type Loop<L> = fn(&mut L, u64) -> Duration;
    let mut loops: Vec<(&str, Loop<_>)> = vec![
        ("transport_one_way", one_way),
        ("transport_round_trip", round_trip),
    ];
    if streams {
        loops.push(("transport_stream", stream));
    }
    for (group_name, run) in loops {
        let mut group = c.benchmark_group(group_name);
        group.throughput(Throughput::Bytes(bytes as u64));
        group.bench_function(BenchmarkId::new(transport, payload), |b| {
            b.iter_custom(|iters| run(link, iters))
        });
        group.finish();
    }
}

/// The iceoryx2 side: a publisher of trajectories or weights, and the label subscriber the
/// echo thread answers on.
struct Iceoryx2 {
    trajectories: huge_ipc::TrajectoryPublisher,
    weights_out: huge_ipc::WeightPublisher,
    labels: huge_ipc::LabelSubscriber,
    waiter: Waiter,
    t: Trajectory,
    w: Vec<f32>,
    weights: bool,
    _node: RunNode,
}

impl Link for Iceoryx2 {
    fn send(&mut self, stamp_ns: u64, what: u64) {
        if self.weights {
            self.weights_out.publish_weights(stamp_ns, &self.w).unwrap();
        } else {
            self.t.episode = stamp_ns;
            self.t.policy_version = what;
            self.trajectories.publish(&self.t).unwrap();
        }
    }

    fn answer(&mut self) -> u64 {
        loop {
            if let Some(label) = self.labels.receive().unwrap() {
                return label.query.id;
            }
            self.waiter
                .wait(&[&self.labels as &dyn WakeSource], Duration::from_secs(5))
                .unwrap();
        }
    }
}

fn bench_iceoryx2(c: &mut Criterion, name: &str, floats: usize, weights: bool) {
    let run = RunId::new(&format!("bench-{}-{floats}", std::process::id())).unwrap();
    let (ready_tx, ready_rx) = mpsc::channel();
    let echo_run = run.clone();
    // The receiving side: takes each message as it comes, measures its one-way time, answers
    // when asked to with a label carrying that time.
    let echo = std::thread::spawn(move || {
        let node = RunNode::join(&echo_run, "echo").unwrap();
        let trajectories = node.trajectory_subscriber().unwrap();
        let weights_in = node.weight_subscriber(Model::Policy).unwrap();
        let labels = node.label_publisher().unwrap();
        let waiter = Waiter::new().unwrap();
        ready_tx.send(()).unwrap();
        loop {
            waiter
                .wait(
                    &[&trajectories as &dyn WakeSource, &weights_in],
                    Duration::from_secs(1),
                )
                .unwrap();
            let mut answer = None;
            while let Some(t) = trajectories.receive().unwrap() {
                let one_way = now_ns() - t.episode();
                // Touch the payload's end, as a consumer reading it would.
                std::hint::black_box(t.states()[t.states().len() - 1]);
                match t.policy_version() {
                    STOP => return,
                    ACK => answer = Some(one_way),
                    _ => {}
                }
            }
            if let Some(w) = weights_in.receive_latest().unwrap() {
                let one_way = now_ns() - w.version();
                std::hint::black_box(w.weights()[w.weights().len() - 1]);
                answer = Some(one_way);
            }
            if let Some(ns) = answer {
                labels
                    .publish(&Label::new(
                        Query {
                            id: ns,
                            goal: Vec::new(),
                            left: Vec::new(),
                            right: Vec::new(),
                            policy_version: 0,
                            selector_version: 0,
                        },
                        Answer::Left,
                    ))
                    .unwrap();
            }
        }
    });
    ready_rx.recv().unwrap();
    let node = RunNode::join(&run, "bench").unwrap();
    let trajectories = node.trajectory_publisher(floats).unwrap();
    let weights_out = node.weight_publisher(Model::Policy, floats).unwrap();
    let labels = node.label_subscriber().unwrap();
    while trajectories.consumers() == 0 || weights_out.consumers() == 0 {
        std::thread::sleep(Duration::from_millis(10));
    }
    let t = trajectory(floats);
    let bytes = if weights { floats * 4 } else { bytes_of(&t) };
    let mut link = Iceoryx2 {
        trajectories,
        weights_out,
        labels,
        waiter: Waiter::new().unwrap(),
        t,
        w: vec![1.0f32; floats],
        weights,
        _node: node,
    };
    bench_link(c, "iceoryx2", name, bytes, &mut link, !weights);
    link.weights = false;
    link.send(0, STOP);
    echo.join().unwrap();
    // Both nodes gone, the run's last files (the nodes' records) can go too.
    drop(link);
    let _ = huge_ipc::cleanup_stale(&run);
}

/// The baseline: length-prefixed bincode over a Unix domain socket pair.
struct Socket {
    stream: UnixStream,
    wire: WireTrajectory,
    reply: Vec<u8>,
}

impl Link for Socket {
    fn send(&mut self, stamp_ns: u64, what: u64) {
        self.wire.episode = stamp_ns;
        self.wire.policy_version = what;
        let bytes = bincode::serialize(&self.wire).unwrap();
        self.stream
            .write_all(&(bytes.len() as u64).to_le_bytes())
            .unwrap();
        self.stream.write_all(&bytes).unwrap();
    }

    fn answer(&mut self) -> u64 {
        let mut len = [0u8; 8];
        self.stream.read_exact(&mut len).unwrap();
        self.reply.resize(u64::from_le_bytes(len) as usize, 0);
        self.stream.read_exact(&mut self.reply).unwrap();
        let (one_way, _): (u64, u8) = bincode::deserialize(&self.reply).unwrap();
        one_way
    }
}

fn bench_socket(c: &mut Criterion, name: &str, floats: usize, streams: bool) {
    let (a, mut b_sock) = UnixStream::pair().unwrap();
    let echo = std::thread::spawn(move || {
        let mut len = [0u8; 8];
        let mut buf = Vec::new();
        loop {
            b_sock.read_exact(&mut len).unwrap();
            buf.resize(u64::from_le_bytes(len) as usize, 0);
            b_sock.read_exact(&mut buf).unwrap();
            let t: WireTrajectory = bincode::deserialize(&buf).unwrap();
            let one_way = now_ns() - t.episode;
            std::hint::black_box(t.states[t.states.len() - 1]);
            match t.policy_version {
                STOP => return,
                ACK => {
                    let label = bincode::serialize(&(one_way, 0u8)).unwrap();
                    b_sock
                        .write_all(&(label.len() as u64).to_le_bytes())
                        .unwrap();
                    b_sock.write_all(&label).unwrap();
                }
                _ => {}
            }
        }
    });
    let t = trajectory(floats);
    let bytes = bytes_of(&t);
    let mut link = Socket {
        stream: a,
        wire: WireTrajectory {
            worker: 0,
            episode: 0,
            policy_version: 0,
            selector_version: 0,
            obs_dim: 4,
            action_dim: 1,
            commanded_goal: t.commanded_goal.clone(),
            states: t.states.clone(),
            actions: t.actions.clone(),
        },
        reply: Vec::new(),
    };
    bench_link(
        c,
        "serde_bincode_unix_socket",
        name,
        bytes,
        &mut link,
        streams,
    );
    link.send(0, STOP);
    echo.join().unwrap();
}

/// Publish and receive on one thread: the hand-off's cost without a context switch.
fn bench_same_thread(c: &mut Criterion, name: &str, floats: usize, weights: bool) {
    let run = RunId::new(&format!("bench-st-{}-{floats}", std::process::id())).unwrap();
    let node = RunNode::join(&run, "bench").unwrap();
    let trajectories_in = node.trajectory_subscriber().unwrap();
    let weights_in = node.weight_subscriber(Model::Policy).unwrap();
    let trajectories = node.trajectory_publisher(floats).unwrap();
    let weights_out = node.weight_publisher(Model::Policy, floats).unwrap();
    let waiter = Waiter::new().unwrap();
    let t = trajectory(floats);
    let w = vec![1.0f32; floats];
    let mut group = c.benchmark_group("transport_same_thread");
    let bytes = if weights { floats * 4 } else { bytes_of(&t) };
    group.throughput(Throughput::Bytes(bytes as u64));
    group.bench_function(BenchmarkId::new("iceoryx2", name), |b| {
        let mut version = 0;
        b.iter(|| {
            if weights {
                version += 1;
                weights_out.publish_weights(version, &w).unwrap();
                // The notification is already there: this takes it without sleeping.
                waiter
                    .wait(&[&weights_in as &dyn WakeSource], Duration::from_secs(1))
                    .unwrap();
                let view = weights_in.receive_latest().unwrap().unwrap();
                std::hint::black_box(view.weights()[floats - 1]);
            } else {
                trajectories.publish(&t).unwrap();
                waiter
                    .wait(
                        &[&trajectories_in as &dyn WakeSource],
                        Duration::from_secs(1),
                    )
                    .unwrap();
                let view = trajectories_in.receive().unwrap().unwrap();
                std::hint::black_box(view.states()[view.states().len() - 1]);
            }
        })
    });
    // The baseline: iceoryx2's own publish-subscribe on the same bytes, as its benchmark does
    // it (loan, write, send, receive, one thread, no event layer), measured in the same run.
    // What the project's ports add on top: the header and its checks, back-pressure counters,
    // the notification and the wait that consumes it.
    let raw = RawIceoryx2::new(&format!("bench-raw-{}-{floats}", std::process::id()), bytes);
    let payload = vec![7u8; bytes];
    group.bench_function(BenchmarkId::new("iceoryx2_raw", name), |b| {
        b.iter(|| std::hint::black_box(raw.hand_off(&payload)))
    });
    group.finish();
    drop((trajectories_in, weights_in, trajectories, weights_out, node));
    let _ = huge_ipc::cleanup_stale(&run);
}

/// A bare iceoryx2 publish-subscribe service of bytes: publisher and subscriber on one node.
struct RawIceoryx2 {
    publisher: iceoryx2::port::publisher::Publisher<iceoryx2::prelude::ipc::Service, [u8], ()>,
    subscriber: iceoryx2::port::subscriber::Subscriber<iceoryx2::prelude::ipc::Service, [u8], ()>,
    _node: iceoryx2::node::Node<iceoryx2::prelude::ipc::Service>,
}

impl RawIceoryx2 {
    fn new(name: &str, bytes: usize) -> Self {
        use iceoryx2::prelude::*;
        let node = NodeBuilder::new().create::<ipc::Service>().unwrap();
        let service = node
            .service_builder(&ServiceName::new(name).unwrap())
            .publish_subscribe::<[u8]>()
            .open_or_create()
            .unwrap();
        let publisher = service
            .publisher_builder()
            .initial_max_slice_len(bytes)
            .create()
            .unwrap();
        let subscriber = service.subscriber_builder().create().unwrap();
        RawIceoryx2 {
            publisher,
            subscriber,
            _node: node,
        }
    }

    fn hand_off(&self, payload: &[u8]) -> u8 {
        let sample = self.publisher.loan_slice_uninit(payload.len()).unwrap();
        let sample = sample.write_from_slice(payload);
        sample.send().unwrap();
        let received = self.subscriber.receive().unwrap().unwrap();
        received.payload()[payload.len() - 1]
    }
}

const PAYLOADS: [(&str, usize, bool); 4] = [
    // 3 steps, 92 bytes: the fixed cost of a hand-off, to hold against iceoryx2's own benchmark.
    ("trajectory_3_steps", 16, false),
    ("trajectory_64KiB", 16 * 1024, false),
    ("trajectory_600KiB", 150 * 1024, false),
    ("weights_3MB", 750 * 1024, true),
];

fn transport(c: &mut Criterion) {
    for (name, floats, weights) in PAYLOADS {
        bench_iceoryx2(c, name, floats, weights);
        bench_socket(c, name, floats, !weights);
        bench_same_thread(c, name, floats, weights);
    }
}

/// The ratios of this run: serialized baseline / iceoryx2, per group and payload.
fn ratios() {
    for group in [
        "transport_one_way",
        "transport_round_trip",
        "transport_stream",
    ] {
        for (name, _, _) in PAYLOADS {
            let ours = common::estimate(group, &format!("iceoryx2/{name}"));
            let base = common::estimate(group, &format!("serde_bincode_unix_socket/{name}"));
            if let (Some(ours), Some(base)) = (ours, base) {
                common::print_ratio(
                    &format!("{group}/{name}"),
                    ours,
                    "serde+bincode over a Unix socket",
                    base,
                );
            }
        }
    }
}

/// The project's same-thread hand-off against bare iceoryx2 on the same bytes (the target:
/// within 2x).
fn overhead_ratios() {
    for (name, _, _) in PAYLOADS {
        let ours = common::estimate("transport_same_thread", &format!("iceoryx2/{name}"));
        let raw = common::estimate("transport_same_thread", &format!("iceoryx2_raw/{name}"));
        if let (Some(ours), Some(raw)) = (ours, raw) {
            println!(
                "transport_same_thread/{name}: the project's ports {:.2} us, bare iceoryx2 {:.2} us: {:.2}x the bare cost",
                ours.median_ns / 1e3,
                raw.median_ns / 1e3,
                ours.median_ns / raw.median_ns
            );
        }
    }
}

criterion_group!(benches, transport);

fn main() {
    benches();
    Criterion::default().configure_from_args().final_summary();
    if common::measuring() {
        ratios();
        overhead_ratios();
    }
}
