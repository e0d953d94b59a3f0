//! Ports within one process: policies and refusals that need no second process to show.

use std::time::{Duration, Instant};

use huge_ipc::{cleanup_stale, leftover_files, IpcError, RunId, RunNode, Waiter};
use huge_protocol::{
    Answer, EpisodeKind, EvalRecord, Label, Model, Query, Trajectory, WeightSnapshot,
    PROTOCOL_VERSION,
};

fn run_for(test: &str) -> RunId {
    RunId::new(&format!("{test}-{}", std::process::id())).unwrap()
}

/// Removes whatever a test's run left, when the test ends (declare it before the nodes).
struct RunGuard(RunId);

impl Drop for RunGuard {
    fn drop(&mut self) {
        let _ = cleanup_stale(&self.0);
    }
}

fn small_trajectory(episode: u64) -> Trajectory {
    let mut t = Trajectory::with_capacity(2, 1, 2, 3);
    t.episode = episode;
    t.kind = EpisodeKind::Eval;
    t.commanded_goal = vec![9.0, 8.0];
    t.states
        .extend_from_slice(&[0.0, 0.0, 1.0, 0.0, 2.0, 0.0, 3.0, 0.0]);
    t.actions.extend_from_slice(&[5.0, 6.0, 7.0]);
    t
}

fn query(id: u64) -> Query {
    Query {
        id,
        goal: vec![1.0, 2.0],
        left: vec![0.5; 4],
        right: vec![0.25; 4],
        policy_version: 1,
        selector_version: 2,
    }
}

#[test]
fn a_message_of_another_protocol_version_is_counted_and_skipped_and_the_stream_goes_on() {
    // Regression: a refused message was an error, and every actor's receive ended the actor
    // with `?`: one bad peer could crash-loop a run's learner.
    let run = run_for("version");
    let _guard = RunGuard(run.clone());
    let node = RunNode::join(&run, "learner").unwrap();
    let subscriber = node.trajectory_subscriber().unwrap();
    let publisher = node.trajectory_publisher(64).unwrap();

    for episode in 1..=2 {
        publisher
            .publish_claiming_protocol(&small_trajectory(episode), PROTOCOL_VERSION + 1)
            .unwrap();
    }
    publisher.publish(&small_trajectory(3)).unwrap();

    assert_eq!(subscriber.receive().unwrap().unwrap().episode(), 3);
    assert!(subscriber.receive().unwrap().is_none());
    assert_eq!(subscriber.stats().refused, 2);
    assert_eq!(subscriber.stats().received, 1);
}

#[test]
fn a_peer_of_another_protocol_version_cannot_open_a_topic_and_is_told_which() {
    let run = run_for("peer");
    let _guard = RunGuard(run.clone());
    let node = RunNode::join(&run, "learner").unwrap();
    let _subscriber = node.trajectory_subscriber().unwrap();
    let _weights = node.weight_subscriber(Model::Policy).unwrap();

    let stranger =
        RunNode::join_speaking_protocol(&run, "rollout-0", PROTOCOL_VERSION + 1).unwrap();
    let error = stranger.trajectory_publisher(64).err().unwrap();
    let message = error.to_string();
    eprintln!("{message}");
    assert!(
        matches!(error, IpcError::IncompatiblePeer { .. }),
        "{error:?}"
    );
    assert!(
        message.contains(&format!("huge/{run}/trajectories")),
        "{message}"
    );
    assert!(message.contains("protocol version"), "{message}");
    assert!(stranger.weight_publisher(Model::Policy, 8).is_err());
}

#[test]
fn a_blocked_publisher_gives_up_after_max_block_and_counts_it() {
    let run = run_for("block");
    let _guard = RunGuard(run.clone());
    let node = RunNode::join(&run, "rollout-0")
        .unwrap()
        .with_max_block(Duration::from_millis(50));
    let subscriber = node.trajectory_subscriber().unwrap();
    let publisher = node.trajectory_publisher(64).unwrap();

    // The consumer's queue holds 16; it never reads.
    for episode in 0..16 {
        publisher.publish(&small_trajectory(episode)).unwrap();
    }
    let started = Instant::now();
    let error = publisher.publish(&small_trajectory(16)).unwrap_err();
    let waited = started.elapsed();
    eprintln!("{error} (after {waited:?})");
    assert!(
        matches!(error, IpcError::DeliveryTimedOut { .. }),
        "{error:?}"
    );
    assert!(waited >= Duration::from_millis(50), "{waited:?}");
    let stats = publisher.stats();
    assert_eq!((stats.sent, stats.waited, stats.undelivered), (16, 1, 1));
    // What was queued is intact and in order.
    for episode in 0..16 {
        assert_eq!(subscriber.receive().unwrap().unwrap().episode(), episode);
    }
    assert!(subscriber.receive().unwrap().is_none());
}

#[test]
fn an_outside_reader_that_stops_reading_never_holds_up_a_producer() {
    // Regression: a monitoring client subscribed to a live run's trajectories and stopped
    // reading; the rollout worker blocked on its full queue and the run aborted.
    let run = run_for("tap");
    let _guard = RunGuard(run.clone());
    let node = RunNode::join(&run, "rollout-0")
        .unwrap()
        .with_max_block(Duration::from_secs(5));
    let learner = node.trajectory_subscriber().unwrap();
    let publisher = node.trajectory_publisher(64).unwrap();
    // One tap reads once and stops; the other never reads at all.
    let stalled_tap = node.trajectory_tap().unwrap();
    let silent_tap = node.trajectory_tap().unwrap();
    assert_eq!(publisher.consumers(), 1, "taps are not the run's consumers");

    publisher.publish(&small_trajectory(0)).unwrap();
    assert_eq!(stalled_tap.receive().unwrap().unwrap().episode(), 0);
    let started = Instant::now();
    let mut learned = vec![learner.receive().unwrap().unwrap().episode()];
    for episode in 1..100 {
        publisher.publish(&small_trajectory(episode)).unwrap();
        learned.push(learner.receive().unwrap().unwrap().episode());
    }
    let took = started.elapsed();

    assert!(
        took < Duration::from_secs(5),
        "the producer waited: {took:?}"
    );
    assert_eq!(
        learned,
        (0..100).collect::<Vec<_>>(),
        "the member got every one"
    );
    let stats = publisher.stats();
    assert_eq!((stats.sent, stats.undelivered), (100, 0), "{stats:?}");
    assert!(stats.outside_dropped > 0, "{stats:?}");
    // The taps still hold the oldest ones that fit, in order.
    assert_eq!(stalled_tap.receive().unwrap().unwrap().episode(), 1);
    assert_eq!(silent_tap.receive().unwrap().unwrap().episode(), 0);
}

#[test]
fn a_producer_waiting_on_a_full_queue_keeps_its_heartbeat() {
    // Regression: a producer blocked on a full queue sent no heartbeat for up to `max_block`
    // (30 s) and the supervisor killed it as hung at 10 s.
    let run = run_for("beat");
    let _guard = RunGuard(run.clone());
    let node = RunNode::join(&run, "rollout-0")
        .unwrap()
        .with_max_block(Duration::from_secs(5));
    let publisher = node.trajectory_publisher(64).unwrap();
    let (ready, subscribed) = std::sync::mpsc::channel();
    let (go, release) = std::sync::mpsc::channel::<()>();
    // A consumer that stops reading (its own node: ports stay on their thread), then reads all.
    let consumer = std::thread::spawn({
        let run = run.clone();
        move || {
            let node = RunNode::join(&run, "learner").unwrap();
            let subscriber = node.trajectory_subscriber().unwrap();
            ready.send(()).unwrap();
            release.recv().unwrap();
            let mut episodes = Vec::new();
            let deadline = Instant::now() + Duration::from_secs(5);
            while episodes.len() < 17 && Instant::now() < deadline {
                match subscriber.receive().unwrap() {
                    Some(t) => episodes.push(t.episode()),
                    None => std::thread::sleep(Duration::from_millis(1)),
                }
            }
            episodes
        }
    });
    subscribed.recv().unwrap();
    for episode in 0..16 {
        publisher.publish(&small_trajectory(episode)).unwrap();
    }
    let beat_every = Duration::from_millis(50);
    let mut beats = Vec::new();
    let started = Instant::now();
    let mut release_at_sixth_beat = Some(go);
    publisher
        .publish_with_heartbeat(&small_trajectory(16), &mut || {
            beats.push(Instant::now());
            if beats.len() == 6 {
                // The consumer reads again after the producer has waited a while.
                release_at_sixth_beat.take().unwrap().send(()).unwrap();
            }
            beat_every
        })
        .unwrap();
    let waited = started.elapsed();
    let gaps: Vec<Duration> = beats.windows(2).map(|w| w[1] - w[0]).collect();
    eprintln!("waited {waited:?}, {} beats, gaps {gaps:?}", beats.len());
    assert!(beats.len() >= 6, "{} beats in {waited:?}", beats.len());
    let longest = gaps.iter().max().copied().unwrap_or_default();
    assert!(
        longest < beat_every * 4,
        "the producer went {longest:?} without a heartbeat while it waited"
    );
    // Delivered once, in order, though it was sent once per beat.
    assert_eq!(consumer.join().unwrap(), (0..17).collect::<Vec<_>>());
    let stats = publisher.stats();
    assert_eq!((stats.sent, stats.waited, stats.undelivered), (17, 1, 0));
}

#[test]
fn queries_beyond_a_hundred_and_twenty_eight_unanswered_are_refused_at_once_and_labels_come_back() {
    let run = run_for("queries");
    let _guard = RunGuard(run.clone());
    let node = RunNode::join(&run, "selector").unwrap();
    let queries_in = node.query_subscriber().unwrap();
    let queries_out = node.query_publisher().unwrap();
    let labels_in = node.label_subscriber().unwrap();
    let labels_out = node.label_publisher().unwrap();

    for id in 0..128 {
        queries_out.publish(&query(id)).unwrap();
    }
    let started = Instant::now();
    let error = queries_out.publish(&query(128)).unwrap_err();
    assert!(matches!(error, IpcError::ConsumerFull { .. }), "{error:?}");
    assert!(started.elapsed() < Duration::from_millis(20));
    assert_eq!(queries_out.stats().undelivered, 1);

    let too_big = Query {
        left: vec![0.0; 65],
        right: vec![0.0; 65],
        ..query(99)
    };
    assert!(matches!(
        queries_out.publish(&too_big),
        Err(IpcError::Unsendable { .. })
    ));

    let first = queries_in.receive().unwrap().unwrap();
    assert_eq!(first, query(0));
    labels_out
        .publish(&Label::new(first.clone(), Answer::Right))
        .unwrap();
    assert_eq!(
        labels_in.receive().unwrap(),
        Some(Label::new(query(0), Answer::Right))
    );
}

#[test]
fn every_evaluation_record_reaches_the_supervisor_once_and_in_order() {
    let run = run_for("evals");
    let _guard = RunGuard(run.clone());
    let supervisor = RunNode::join(&run, "supervisor").unwrap();
    let worker = RunNode::join(&run, "rollout-0").unwrap();
    let evals_in = supervisor.eval_subscriber().unwrap();
    let evals_out = worker.eval_publisher().unwrap();
    // Two evaluations before the reader looks: both arrive, not only the latest.
    for evaluation in 1..=2 {
        evals_out
            .publish(&EvalRecord {
                evaluation,
                episodes: 50 * evaluation,
                success: 0.5,
                distance: 0.25,
                robust_success: 0.25,
                robust_distance: 0.5,
            })
            .unwrap();
    }
    let got: Vec<u64> = std::iter::from_fn(|| evals_in.receive().unwrap())
        .map(|e| e.evaluation)
        .collect();
    assert_eq!(got, [1, 2]);
}

#[test]
fn a_weight_reader_sees_only_the_newest_of_several_unread_snapshots() {
    let run = run_for("newest");
    let _guard = RunGuard(run.clone());
    let node = RunNode::join(&run, "rollout-0").unwrap();
    let reader = node.weight_subscriber(Model::Selector).unwrap();
    let writer = node.weight_publisher(Model::Selector, 16).unwrap();
    for version in 1..=5 {
        writer
            .publish(&WeightSnapshot {
                model: Model::Selector,
                version,
                weights: vec![version as f32; 16],
            })
            .unwrap();
    }
    let wrong_model = WeightSnapshot {
        model: Model::Policy,
        version: 6,
        weights: vec![0.0; 16],
    };
    assert!(writer.publish(&wrong_model).is_err());
    let latest = reader.receive_latest().unwrap().unwrap();
    assert_eq!(latest.version(), 5);
    assert_eq!(latest.to_owned().weights, vec![5.0; 16]);
    drop(latest);
    assert!(reader.receive_latest().unwrap().is_none());
    assert_eq!(writer.stats().waited, 0);
}

#[test]
fn a_waiter_wakes_on_whichever_of_several_subscribers_is_notified_or_times_out() {
    let run = run_for("waiter");
    let _guard = RunGuard(run.clone());
    let node = RunNode::join(&run, "selector").unwrap();
    let trajectories = node.trajectory_subscriber().unwrap();
    let labels = node.label_subscriber().unwrap();
    let labels_out = node.label_publisher().unwrap();
    let waiter = Waiter::new().unwrap();

    let started = Instant::now();
    let wake = waiter
        .wait(&[&trajectories, &labels], Duration::from_millis(30))
        .unwrap();
    assert!(wake.timed_out());
    assert!(started.elapsed() >= Duration::from_millis(25));

    labels_out
        .publish(&Label::new(query(1), Answer::DontKnow))
        .unwrap();
    let wake = waiter
        .wait(&[&trajectories, &labels], Duration::from_secs(5))
        .unwrap();
    assert!(!wake.is_ready(0) && wake.is_ready(1), "{wake:?}");
    assert!(labels.receive().unwrap().is_some());
    // The notification was consumed: the next wait sleeps until its timeout.
    let wake = waiter
        .wait(&[&trajectories, &labels], Duration::from_millis(10))
        .unwrap();
    assert!(wake.timed_out());
}

#[test]
fn a_finished_run_leaves_no_files_once_cleaned_up() {
    let run = run_for("finished");
    {
        let node = RunNode::join(&run, "learner").unwrap();
        let _t = node.trajectory_subscriber().unwrap();
        let _w = node.weight_publisher(Model::Policy, 8).unwrap();
        assert!(!leftover_files(&run).is_empty());
    }
    let report = cleanup_stale(&run).unwrap();
    assert_eq!(report.alive_nodes, 0);
    let left = leftover_files(&run);
    assert!(left.is_empty(), "{left:#?}");
}

#[test]
fn a_trajectory_far_larger_than_the_publishers_hint_still_arrives_intact() {
    let run = run_for("grow");
    let _guard = RunGuard(run.clone());
    let node = RunNode::join(&run, "rollout-0").unwrap();
    let subscriber = node.trajectory_subscriber().unwrap();
    let publisher = node.trajectory_publisher(16).unwrap();
    let small = small_trajectory(1);
    let mut large = Trajectory::with_capacity(8, 2, 3, 500);
    large.episode = 2;
    large.commanded_goal = vec![1.0, 2.0, 3.0];
    large.states.extend((0..501 * 8).map(|i| i as f32));
    large.actions.extend((0..500 * 2).map(|i| -(i as f32)));
    publisher.publish(&small).unwrap();
    publisher.publish(&large).unwrap();
    publisher.publish(&small).unwrap();
    assert_eq!(subscriber.receive().unwrap().unwrap().to_owned(), small);
    assert_eq!(subscriber.receive().unwrap().unwrap().to_owned(), large);
    assert_eq!(subscriber.receive().unwrap().unwrap().to_owned(), small);
}

#[test]
fn a_publisher_streaming_into_a_slower_consumer_blocks_but_never_stalls_or_loses_an_episode() {
    // The shape of a hang seen once in the transport bench (a publisher running into a full
    // subscriber queue again and again): 64 KiB episodes back to back into a consumer that
    // sleeps on its Waiter between drains and is slowed further every few messages.
    const EPISODES: u64 = 3000;
    let run = run_for("stream");
    let _guard = RunGuard(run.clone());
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let (done_tx, done_rx) = std::sync::mpsc::channel();
    let consumer_run = run.clone();
    let consumer = std::thread::spawn(move || {
        let node = RunNode::join(&consumer_run, "learner").unwrap();
        let trajectories = node.trajectory_subscriber().unwrap();
        let waiter = Waiter::new().unwrap();
        ready_tx.send(()).unwrap();
        let mut next = 1;
        while next <= EPISODES {
            while let Some(t) = trajectories.receive().unwrap() {
                assert_eq!(t.episode(), next, "episodes out of order or lost");
                next += 1;
                if next % 7 == 0 {
                    std::thread::sleep(Duration::from_micros(200));
                }
            }
            waiter
                .wait(&[&trajectories], Duration::from_millis(100))
                .unwrap();
        }
        done_tx.send(next - 1).unwrap();
    });
    ready_rx.recv().unwrap();
    let node = RunNode::join(&run, "rollout-0").unwrap();
    let publisher = node.trajectory_publisher(16 * 1024).unwrap();
    while publisher.consumers() == 0 {
        std::thread::sleep(Duration::from_millis(1));
    }
    let mut t = Trajectory::with_capacity(4, 1, 4, 3276);
    t.states.extend((0..3277 * 4).map(|i| i as f32));
    t.actions.extend((0..3276).map(|i| (i % 4) as f32));
    let started = Instant::now();
    for episode in 1..=EPISODES {
        t.episode = episode;
        publisher.publish(&t).unwrap();
    }
    let received = done_rx
        .recv_timeout(Duration::from_secs(120))
        .expect("the consumer did not get every episode within 120 s");
    assert_eq!(received, EPISODES);
    // Its node must be gone before the guard cleans up, or the node's files stay behind.
    consumer.join().unwrap();
    let stats = publisher.stats();
    assert_eq!(stats.sent, EPISODES);
    assert_eq!(stats.undelivered, 0);
    eprintln!(
        "{EPISODES} episodes of 64 KiB in {:?}; the publisher waited on a full queue {} times",
        started.elapsed(),
        stats.waited
    );
}

#[test]
fn a_wait_interrupted_by_a_signal_is_a_wake_without_news_not_an_error() {
    // Regression: a SIGTERM or Ctrl-C arriving while an actor waited on one source made the
    // wait fail ("waiter: waiting failed: InterruptSignal"), so the actor died with an error
    // instead of seeing its stop flag (a multi-process pusher run lost its rollout worker and
    // labeller that way).
    extern "C" fn ignore(_: libc::c_int) {}
    // SAFETY: installs a handler that does nothing, without SA_RESTART, so that the blocked
    // receive returns EINTR as it does under the actors' own signal handlers.
    unsafe {
        let mut action: libc::sigaction = std::mem::zeroed();
        action.sa_sigaction = ignore as *const () as usize;
        action.sa_flags = 0;
        libc::sigemptyset(&mut action.sa_mask);
        assert_eq!(
            libc::sigaction(libc::SIGUSR1, &action, std::ptr::null_mut()),
            0
        );
    }
    let run = run_for("interrupt");
    let _guard = RunGuard(run.clone());
    let node = RunNode::join(&run, "learner").unwrap();
    let trajectories = node.trajectory_subscriber().unwrap();
    let waiter = Waiter::new().unwrap();
    // SAFETY: the id of this thread, signalled below while it waits.
    let me = unsafe { libc::pthread_self() };
    let signaller = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(200));
        // SAFETY: this test's own thread, which is blocked in the wait below.
        unsafe { libc::pthread_kill(me, libc::SIGUSR1) };
    });
    let started = Instant::now();
    let wake = waiter.wait(&[&trajectories], Duration::from_secs(3));
    signaller.join().unwrap();
    let wake = wake.expect("an interrupted wait must not be an error");
    assert!(wake.timed_out());
    eprintln!("the wait returned after {:?}", started.elapsed());
}

#[test]
fn a_wait_with_a_zero_timeout_returns_at_once_when_nothing_was_sent() {
    // Regression: with one source, a zero timeout went to iceoryx2's timed wait, whose socket
    // timeout of zero means "block": the learner, polling while it owed updates, slept until
    // the next trajectory, and a multi-process pusher run spent most of its time in its rollout
    // worker's 5 s learner-stall wait (192 of them in one run).
    let run = run_for("zero-timeout");
    let _guard = RunGuard(run.clone());
    let (done, finished) = std::sync::mpsc::channel();
    let waiting = run.clone();
    // The waits run in a thread so that a wait that blocks fails the test instead of hanging
    // it (the thread dies with the test process).
    let waiting_thread = std::thread::spawn(move || {
        let node = RunNode::join(&waiting, "learner").unwrap();
        let trajectories = node.trajectory_subscriber().unwrap();
        let waiter = Waiter::new().unwrap();
        for timeout in [Duration::ZERO, Duration::from_nanos(500)] {
            let wake = waiter.wait(&[&trajectories], timeout).unwrap();
            assert!(wake.timed_out());
            done.send(timeout).unwrap();
        }
    });
    for expected in [Duration::ZERO, Duration::from_nanos(500)] {
        let returned = finished
            .recv_timeout(Duration::from_secs(5))
            .unwrap_or_else(|_| panic!("a wait of {expected:?} with nothing sent did not return"));
        assert_eq!(returned, expected);
    }
    // Its node must be gone before the guard cleans up, or the node's files stay behind.
    waiting_thread.join().unwrap();
}
