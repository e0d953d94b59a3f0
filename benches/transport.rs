//! Trajectory and weight hand-off between two threads over the project's iceoryx2 ports,
//! against the same data serialized with serde (bincode) over a Unix domain socket, in the
//! same run: `./huge bench --bench transport`.
//!
//! Each iteration is a round trip: the payload goes one way, a 16-byte label comes back, and
//! both receivers block in the kernel (a WaitSet for iceoryx2, `read` for the socket), as
//! the actors do. Half a round trip is an upper bound of the one-way hand-off.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use huge_ipc::{RunId, RunNode, Waiter, WakeSource};
use huge_protocol::{Answer, EpisodeKind, Label, Model, Trajectory};
use serde::{Deserialize, Serialize};
use std::io::{Read, Write};
use std::os::unix::net::UnixStream;
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// A trajectory of `floats` payload floats (4-D states, 1-D actions).
fn trajectory(floats: usize) -> Trajectory {
    let len = floats / 5;
    let mut t = Trajectory::with_capacity(4, 1, 4, len);
    t.states.extend((0..(len + 1) * 4).map(|i| i as f32));
    t.actions.extend((0..len).map(|i| (i % 9) as f32));
    t.kind = EpisodeKind::Explore;
    t
}

/// The serialized baseline's message: the same fields, with serde.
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

fn bench_iceoryx2(c: &mut Criterion, name: &str, floats: usize, weights: bool) {
    let run = RunId::new(&format!("bench-{}-{floats}", std::process::id())).unwrap();
    let (ready_tx, ready_rx) = mpsc::channel();
    let echo_run = run.clone();
    // The echo side: receive the payload, touch it, answer with a label.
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
            // The last float of a payload is its marker: 0 ends the echo.
            let mut marker = None;
            while let Some(t) = trajectories.receive().unwrap() {
                marker = Some(t.states()[t.states().len() - 1] as u64);
            }
            if let Some(w) = weights_in.receive_latest().unwrap() {
                marker = Some(w.weights()[w.weights().len() - 1] as u64);
            }
            match marker {
                Some(0) => return,
                Some(v) => labels
                    .publish(&Label {
                        query_id: v,
                        answer: Answer::Left,
                    })
                    .unwrap(),
                None => {}
            }
        }
    });
    ready_rx.recv().unwrap();
    let node = RunNode::join(&run, "bench").unwrap();
    let trajectories = node.trajectory_publisher(floats).unwrap();
    let weights_out = node.weight_publisher(Model::Policy, floats).unwrap();
    let labels = node.label_subscriber().unwrap();
    let waiter = Waiter::new().unwrap();
    while trajectories.consumers() == 0 || weights_out.consumers() == 0 {
        std::thread::sleep(Duration::from_millis(10));
    }
    let mut t = trajectory(floats);
    let mut w = vec![1.0f32; floats];
    let mut group = c.benchmark_group("transport_round_trip");
    group.throughput(Throughput::Bytes((floats * 4) as u64));
    group.bench_function(BenchmarkId::new("iceoryx2", name), |b| {
        b.iter_custom(|iters| {
            let start = Instant::now();
            for i in 0..iters {
                let marker = (i % 1000 + 1) as f32;
                if weights {
                    *w.last_mut().unwrap() = marker;
                    weights_out.publish_weights(i + 1, &w).unwrap();
                } else {
                    *t.states.last_mut().unwrap() = marker;
                    trajectories.publish(&t).unwrap();
                }
                loop {
                    if labels.receive().unwrap().is_some() {
                        break;
                    }
                    waiter
                        .wait(&[&labels as &dyn WakeSource], Duration::from_secs(1))
                        .unwrap();
                }
            }
            start.elapsed()
        })
    });
    group.finish();
    // Stop the echo thread: a payload ending in 0.
    *t.states.last_mut().unwrap() = 0.0;
    trajectories.publish(&t).unwrap();
    echo.join().unwrap();
}

fn bench_socket(c: &mut Criterion, name: &str, floats: usize) {
    let (mut a, mut b_sock) = UnixStream::pair().unwrap();
    let echo = std::thread::spawn(move || {
        let mut len = [0u8; 8];
        let mut buf = Vec::new();
        loop {
            if b_sock.read_exact(&mut len).is_err() {
                return;
            }
            buf.resize(u64::from_le_bytes(len) as usize, 0);
            b_sock.read_exact(&mut buf).unwrap();
            let t: WireTrajectory = bincode::deserialize(&buf).unwrap();
            let label = bincode::serialize(&(t.states[t.states.len() - 1] as u64, 0u8)).unwrap();
            b_sock
                .write_all(&(label.len() as u64).to_le_bytes())
                .unwrap();
            b_sock.write_all(&label).unwrap();
        }
    });
    let t = trajectory(floats);
    let mut wire = WireTrajectory {
        worker: 0,
        episode: 0,
        policy_version: 0,
        selector_version: 0,
        obs_dim: 4,
        action_dim: 1,
        commanded_goal: t.commanded_goal.clone(),
        states: t.states.clone(),
        actions: t.actions.clone(),
    };
    let mut group = c.benchmark_group("transport_round_trip");
    group.throughput(Throughput::Bytes((floats * 4) as u64));
    group.bench_function(
        BenchmarkId::new("serde_bincode_unix_socket", name),
        |bench| {
            let mut reply = Vec::new();
            bench.iter(|| {
                *wire.states.last_mut().unwrap() += 1.0;
                let bytes = bincode::serialize(&wire).unwrap();
                a.write_all(&(bytes.len() as u64).to_le_bytes()).unwrap();
                a.write_all(&bytes).unwrap();
                let mut len = [0u8; 8];
                a.read_exact(&mut len).unwrap();
                reply.resize(u64::from_le_bytes(len) as usize, 0);
                a.read_exact(&mut reply).unwrap();
                let _: (u64, u8) = bincode::deserialize(&reply).unwrap();
            })
        },
    );
    group.finish();
    drop(a);
    echo.join().unwrap();
}

fn transport(c: &mut Criterion) {
    // 64 KiB (a state trajectory), 600 KiB (the image case), 3 MB (a weight snapshot).
    for (name, floats) in [
        ("trajectory_64KiB", 16 * 1024),
        ("trajectory_600KiB", 150 * 1024),
    ] {
        bench_iceoryx2(c, name, floats, false);
        bench_socket(c, name, floats);
    }
    bench_iceoryx2(c, "weights_3MB", 750 * 1024, true);
    bench_socket(c, "weights_3MB", 750 * 1024);
}

criterion_group!(benches, transport);
criterion_main!(benches);
