//! The message side of the web labeller: where queries come from and labels go.
//!
//! iceoryx2 ports are not `Send`, so a [`Transport`] is created on, and never leaves, its own
//! thread ([`spawn_transport_thread`]). That thread hands queries (rendered, with the oracle's
//! distances) to the HTTP side over a channel, and publishes the labels the HTTP side sends
//! back, which it only does after the SQLite commit.
//!
//! [`IpcTransport`] is the run's `queries` and `labels` topics; [`MemoryTransport`] feeds
//! queries from a channel and collects labels in memory (tests, demos).

use crate::pool::{Images, Incoming};
use anyhow::{Context, Result};
use huge_envs::{Env, Rgb64};
use huge_ipc::{LabelPublisher, QuerySubscriber, RunId, RunNode, Waiter, WakeSource};
use huge_protocol::{Label, Query};
use std::sync::mpsc::{Receiver, Sender, TryRecvError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Queries in, labels out. Lives on one thread.
pub trait Transport {
    /// Waits at most `timeout` for queries and appends those that arrived to `out`.
    fn receive(&mut self, timeout: Duration, out: &mut Vec<Query>) -> Result<()>;
    /// Sends one label to the goal-selector trainer.
    fn publish(&mut self, label: &Label) -> Result<()>;
}

/// Makes the transport on the transport thread (so that it need not be `Send`).
pub type TransportFactory = Box<dyn FnOnce() -> Result<Box<dyn Transport>> + Send>;

/// The run's iceoryx2 topics: a `QuerySubscriber` waited on in a [`Waiter`], and a
/// `LabelPublisher`.
pub struct IpcTransport {
    queries: QuerySubscriber,
    labels: LabelPublisher,
    waiter: Waiter,
    _node: RunNode,
}

impl IpcTransport {
    /// Joins run `run_id` as node `name` (call on the transport thread).
    pub fn join(run_id: &RunId, name: &str) -> Result<IpcTransport> {
        let node = RunNode::join(run_id, name)
            .with_context(|| format!("joining run {} as {name}", run_id.as_str()))?;
        Ok(IpcTransport {
            queries: node.query_subscriber()?,
            labels: node.label_publisher()?,
            waiter: Waiter::new()?,
            _node: node,
        })
    }

    /// A factory for [`spawn_transport_thread`].
    pub fn factory(run_id: RunId, name: String) -> TransportFactory {
        Box::new(move || Ok(Box::new(IpcTransport::join(&run_id, &name)?) as Box<dyn Transport>))
    }
}

impl Transport for IpcTransport {
    fn receive(&mut self, timeout: Duration, out: &mut Vec<Query>) -> Result<()> {
        let drain = |out: &mut Vec<Query>| -> Result<usize> {
            let mut n = 0;
            while let Some(q) = self.queries.receive()? {
                out.push(q);
                n += 1;
            }
            Ok(n)
        };
        if drain(out)? == 0 {
            self.waiter
                .wait(&[&self.queries as &dyn WakeSource], timeout)?;
            drain(out)?;
        }
        Ok(())
    }

    fn publish(&mut self, label: &Label) -> Result<()> {
        Ok(self.labels.publish(label)?)
    }
}

/// An in-memory transport: queries pushed through [`MemoryHandle::push`], labels collected.
pub struct MemoryTransport {
    queries: Receiver<Query>,
    published: Arc<Mutex<Vec<Label>>>,
    on_publish: Option<Box<dyn FnMut(&Label) + Send>>,
}

/// The test's side of a [`MemoryTransport`].
#[derive(Clone)]
pub struct MemoryHandle {
    queries: Sender<Query>,
    published: Arc<Mutex<Vec<Label>>>,
}

impl MemoryHandle {
    pub fn push(&self, query: Query) {
        let _ = self.queries.send(query);
    }

    /// Every label published so far, in order.
    pub fn published(&self) -> Vec<Label> {
        self.published.lock().expect("not poisoned").clone()
    }
}

impl MemoryTransport {
    pub fn new() -> (MemoryTransport, MemoryHandle) {
        let (tx, rx) = std::sync::mpsc::channel();
        let published = Arc::new(Mutex::new(Vec::new()));
        (
            MemoryTransport {
                queries: rx,
                published: published.clone(),
                on_publish: None,
            },
            MemoryHandle {
                queries: tx,
                published,
            },
        )
    }

    /// Calls `f` with each label just before it counts as published (tests check what is
    /// already on disk at that moment).
    pub fn on_publish(mut self, f: impl FnMut(&Label) + Send + 'static) -> Self {
        self.on_publish = Some(Box::new(f));
        self
    }

    pub fn factory(self) -> TransportFactory {
        Box::new(move || Ok(Box::new(self) as Box<dyn Transport>))
    }
}

impl Transport for MemoryTransport {
    fn receive(&mut self, timeout: Duration, out: &mut Vec<Query>) -> Result<()> {
        match self.queries.recv_timeout(timeout) {
            Ok(q) => out.push(q),
            Err(_) => return Ok(()),
        }
        out.extend(self.queries.try_iter());
        Ok(())
    }

    fn publish(&mut self, label: &Label) -> Result<()> {
        if let Some(f) = &mut self.on_publish {
            f(label);
        }
        self.published
            .lock()
            .expect("not poisoned")
            .push(label.clone());
        Ok(())
    }
}

/// How the transport thread turns a query into what the page shows.
pub struct Renderer {
    pub env: Box<dyn Env>,
    /// Pixels per render pixel of the PNGs (nearest neighbour).
    pub png_scale: u32,
    /// Compute the oracle's distances (simulation).
    pub oracle: bool,
}

impl Renderer {
    pub fn incoming(&self, query: Query) -> Incoming {
        let spec = self.env.spec();
        let mut image = Rgb64::default();
        let mut png = |state: &[f32]| {
            self.env.render(state, Some(&query.goal), &mut image);
            Arc::new(image.to_png_bytes(self.png_scale))
        };
        // The goal as a state: the left state moved so that its goal part is the goal.
        let mut goal_state = query.left.clone();
        if spec.goal_range.end <= goal_state.len() && query.goal.len() == spec.goal_dim() {
            goal_state[spec.goal_range.clone()].copy_from_slice(&query.goal);
        }
        let well_formed = query.left.len() == spec.obs_dim
            && query.right.len() == spec.obs_dim
            && query.goal.len() == spec.goal_dim();
        let images = if well_formed {
            Images {
                left: png(&query.left),
                right: png(&query.right),
                goal: png(&goal_state),
            }
        } else {
            tracing::warn!(
                query = query.id,
                "query does not fit the env ({} obs, {} goal floats): shown blank",
                spec.obs_dim,
                spec.goal_dim()
            );
            let blank = Arc::new(Rgb64::default().to_png_bytes(self.png_scale));
            Images {
                left: blank.clone(),
                right: blank.clone(),
                goal: blank,
            }
        };
        let oracle = (self.oracle && well_formed).then(|| {
            (
                self.env.oracle_distance(&query.left, &query.goal),
                self.env.oracle_distance(&query.right, &query.goal),
            )
        });
        Incoming {
            query,
            images,
            oracle,
            received: Instant::now(),
        }
    }
}

/// Counters the transport thread keeps.
#[derive(Debug, Default)]
pub struct TransportCounters {
    pub queries: std::sync::atomic::AtomicU64,
    pub published: std::sync::atomic::AtomicU64,
}

/// Starts the transport thread. It ends by itself once `labels` is closed (every sender
/// dropped) and everything sent before was published, or when `incoming` is closed, or on
/// a transport error (returned by `join`).
pub fn spawn_transport_thread(
    factory: TransportFactory,
    renderer: Renderer,
    incoming: tokio::sync::mpsc::UnboundedSender<Incoming>,
    labels: Receiver<Label>,
    counters: Arc<TransportCounters>,
    poll: Duration,
    on_exit: impl FnOnce() + Send + 'static,
) -> std::io::Result<JoinHandle<Result<()>>> {
    std::thread::Builder::new()
        .name("web-transport".into())
        .spawn(move || {
            let result = transport_loop(factory, &renderer, &incoming, &labels, &counters, poll);
            if let Err(e) = &result {
                tracing::error!("the transport stopped: {e:#}");
            }
            on_exit();
            result
        })
}

fn transport_loop(
    factory: TransportFactory,
    renderer: &Renderer,
    incoming: &tokio::sync::mpsc::UnboundedSender<Incoming>,
    labels: &Receiver<Label>,
    counters: &TransportCounters,
    poll: Duration,
) -> Result<()> {
    use std::sync::atomic::Ordering::Relaxed;
    let mut transport = factory()?;
    let mut buffer = Vec::new();
    loop {
        loop {
            match labels.try_recv() {
                Ok(label) => {
                    transport.publish(&label)?;
                    counters.published.fetch_add(1, Relaxed);
                }
                Err(TryRecvError::Empty) => break,
                Err(TryRecvError::Disconnected) => return Ok(()),
            }
        }
        transport.receive(poll, &mut buffer)?;
        for query in buffer.drain(..) {
            counters.queries.fetch_add(1, Relaxed);
            if incoming.send(renderer.incoming(query)).is_err() {
                // The HTTP side is gone: publish what it left, then stop.
                while let Ok(label) = labels.try_recv() {
                    transport.publish(&label)?;
                    counters.published.fetch_add(1, Relaxed);
                }
                return Ok(());
            }
        }
    }
}
