//! Which annotator holds which question: leases, overlap, expiry. Pure bookkeeping (no I/O,
//! time passed in), so that every rule can be tested with made-up instants.
//!
//! - A question is handed to at most `overlap` annotators (answers plus live leases), never
//!   twice to one annotator at once, and never again to one who answered it.
//! - A lease lasts the answer time plus a margin; when it runs out the annotator's turn is
//!   recorded as timed out and the question returns to the pool.
//! - The first left/right/don't-know answer is the one published; with `overlap > 1` the
//!   question stays in the pool for the others, whose answers are stored but not published.
//! - A question nobody holds leaves the pool `expiry` after it arrived (the selector trainer
//!   stopped waiting for it by then).

use huge_protocol::{Answer, Query};
use std::collections::{BTreeMap, HashMap, HashSet, VecDeque};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// How many closed question ids are remembered to tell "already answered" or "expired" from
/// "unknown".
const CLOSED_MEMORY: usize = 4096;

/// The PNGs of a question, rendered once when it arrives.
#[derive(Clone, Debug, Default)]
pub struct Images {
    pub left: Arc<Vec<u8>>,
    pub right: Arc<Vec<u8>>,
    pub goal: Arc<Vec<u8>>,
}

/// A query as it reached the web side.
#[derive(Clone, Debug)]
pub struct Incoming {
    pub query: Query,
    pub images: Images,
    /// The oracle's distances of left and right to the goal, when the env has an oracle.
    pub oracle: Option<(f32, f32)>,
    pub received: Instant,
}

#[derive(Clone, Copy, Debug)]
struct Lease {
    since: Instant,
    deadline: Instant,
}

struct Entry {
    incoming: Incoming,
    leases: HashMap<String, Lease>,
    answered_by: HashSet<String>,
    timed_out_by: HashSet<String>,
    answers: usize,
    published: bool,
    /// Rows stored for this question so far (answers and timeouts).
    records: usize,
}

impl Entry {
    fn taken(&self) -> usize {
        self.answers + self.leases.len()
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Closed {
    Answered,
    Expired,
}

/// A timed-out turn the caller must store: an annotator's lease ran out (`annotator` set), or
/// a question left the pool without anyone having taken it (`annotator` None).
#[derive(Clone, Debug)]
pub struct TimedOut {
    pub incoming: Incoming,
    pub annotator: Option<String>,
    pub response_s: Option<f64>,
}

/// A question handed out.
#[derive(Clone, Debug)]
pub struct Handout {
    pub query_id: u64,
    /// Seconds of answer time left (the countdown the page shows).
    pub answer_s: f64,
    /// True if the annotator already held it (a reload of the page).
    pub resumed: bool,
}

/// Why an answer is refused; each maps to a 4xx.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Refusal {
    Unknown,
    AlreadyAnswered,
    AnsweredByOthers,
    Expired,
    LeaseRanOut,
    NotYours,
}

/// What accepting an answer will do, decided before anything is stored.
#[derive(Clone, Debug)]
pub struct Accepted {
    pub incoming: Incoming,
    pub response_s: f64,
    /// True if this answer is the one sent to the selector trainer.
    pub publish: bool,
}

pub struct Pool {
    entries: BTreeMap<u64, Entry>,
    closed: HashMap<u64, Closed>,
    closed_order: VecDeque<u64>,
    overlap: usize,
    answer_time: Duration,
    margin: Duration,
    expiry: Option<Duration>,
}

impl Pool {
    pub fn new(
        overlap: usize,
        answer_time: Duration,
        margin: Duration,
        expiry: Option<Duration>,
    ) -> Pool {
        Pool {
            entries: BTreeMap::new(),
            closed: HashMap::new(),
            closed_order: VecDeque::new(),
            overlap: overlap.max(1),
            answer_time,
            margin,
            expiry,
        }
    }

    /// Questions waiting or handed out.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// Live leases, over all questions.
    pub fn leases(&self) -> usize {
        self.entries.values().map(|e| e.leases.len()).sum()
    }

    pub fn images(&self, query_id: u64) -> Option<&Images> {
        self.entries.get(&query_id).map(|e| &e.incoming.images)
    }

    pub fn get(&self, query_id: u64) -> Option<&Incoming> {
        self.entries.get(&query_id).map(|e| &e.incoming)
    }

    /// Adds a question. An id already present means the selector trainer restarted and
    /// numbers from 1 again: the new question replaces whatever the old one was.
    pub fn insert(&mut self, incoming: Incoming) {
        let id = incoming.query.id;
        self.closed.remove(&id);
        self.entries.insert(
            id,
            Entry {
                incoming,
                leases: HashMap::new(),
                answered_by: HashSet::new(),
                timed_out_by: HashSet::new(),
                answers: 0,
                published: false,
                records: 0,
            },
        );
    }

    fn close(&mut self, id: u64, why: Closed) {
        self.entries.remove(&id);
        if self.closed.insert(id, why).is_none() {
            self.closed_order.push_back(id);
        }
        while self.closed_order.len() > CLOSED_MEMORY {
            if let Some(old) = self.closed_order.pop_front() {
                self.closed.remove(&old);
            }
        }
    }

    /// Ends the leases that ran out and drops the questions that expired; returns the
    /// timed-out turns to store.
    pub fn sweep(&mut self, now: Instant) -> Vec<TimedOut> {
        let mut out = Vec::new();
        let mut expired = Vec::new();
        for (id, e) in self.entries.iter_mut() {
            let ran_out: Vec<(String, Lease)> = e
                .leases
                .iter()
                .filter(|(_, l)| now >= l.deadline)
                .map(|(a, l)| (a.clone(), *l))
                .collect();
            for (annotator, lease) in ran_out {
                e.leases.remove(&annotator);
                e.timed_out_by.insert(annotator.clone());
                e.records += 1;
                out.push(TimedOut {
                    incoming: e.incoming.clone(),
                    annotator: Some(annotator),
                    response_s: Some(lease.deadline.duration_since(lease.since).as_secs_f64()),
                });
            }
            let old = self
                .expiry
                .is_some_and(|x| now.saturating_duration_since(e.incoming.received) >= x);
            if old && e.leases.is_empty() {
                if e.records == 0 {
                    out.push(TimedOut {
                        incoming: e.incoming.clone(),
                        annotator: None,
                        response_s: None,
                    });
                }
                expired.push(*id);
            }
        }
        for id in expired {
            self.close(id, Closed::Expired);
        }
        out
    }

    /// Hands `annotator` a question: the one they already hold, or the oldest one that still
    /// needs answers, unpublished ones first. Call [`Pool::sweep`] first.
    pub fn lease(&mut self, annotator: &str, now: Instant) -> Option<Handout> {
        if let Some((id, lease)) = self
            .entries
            .iter()
            .find_map(|(id, e)| e.leases.get(annotator).map(|l| (*id, *l)))
        {
            let left = (lease.since + self.answer_time).saturating_duration_since(now);
            return Some(Handout {
                query_id: id,
                answer_s: left.as_secs_f64(),
                resumed: true,
            });
        }
        let overlap = self.overlap;
        let expiry = self.expiry;
        let pick = |published: bool| {
            self.entries.iter().find_map(|(id, e)| {
                let fresh =
                    expiry.is_none_or(|x| now.saturating_duration_since(e.incoming.received) < x);
                (e.published == published
                    && fresh
                    && e.taken() < overlap
                    && !e.answered_by.contains(annotator))
                .then_some(*id)
            })
        };
        let id = pick(false).or_else(|| pick(true))?;
        let entry = self.entries.get_mut(&id).expect("picked from the pool");
        entry.leases.insert(
            annotator.to_owned(),
            Lease {
                since: now,
                deadline: now + self.answer_time + self.margin,
            },
        );
        Some(Handout {
            query_id: id,
            answer_s: self.answer_time.as_secs_f64(),
            resumed: false,
        })
    }

    /// Whether `annotator` may answer `query_id` now, and what the answer would do. Changes
    /// nothing; call [`Pool::sweep`] first and [`Pool::record`] once the answer is stored.
    pub fn check(
        &self,
        query_id: u64,
        annotator: &str,
        answer: Answer,
        now: Instant,
    ) -> Result<Accepted, Refusal> {
        let Some(e) = self.entries.get(&query_id) else {
            return Err(match self.closed.get(&query_id) {
                Some(Closed::Answered) => Refusal::AnsweredByOthers,
                Some(Closed::Expired) => Refusal::Expired,
                None => Refusal::Unknown,
            });
        };
        if e.answered_by.contains(annotator) {
            return Err(Refusal::AlreadyAnswered);
        }
        let Some(lease) = e.leases.get(annotator) else {
            return Err(if e.timed_out_by.contains(annotator) {
                Refusal::LeaseRanOut
            } else {
                Refusal::NotYours
            });
        };
        if now >= lease.deadline {
            return Err(Refusal::LeaseRanOut);
        }
        Ok(Accepted {
            incoming: e.incoming.clone(),
            response_s: now.saturating_duration_since(lease.since).as_secs_f64(),
            publish: answer != Answer::TimedOut && !e.published,
        })
    }

    /// Books a stored answer: ends the lease; an answer counts toward the overlap, a skip
    /// (timed out) returns the question to the pool.
    pub fn record(&mut self, query_id: u64, annotator: &str, answer: Answer) {
        let Some(e) = self.entries.get_mut(&query_id) else {
            return;
        };
        e.leases.remove(annotator);
        e.records += 1;
        if answer == Answer::TimedOut {
            e.timed_out_by.insert(annotator.to_owned());
            return;
        }
        e.answered_by.insert(annotator.to_owned());
        e.answers += 1;
        e.published = true;
        if e.answers >= self.overlap {
            self.close(query_id, Closed::Answered);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn incoming(id: u64, at: Instant) -> Incoming {
        Incoming {
            query: Query {
                id,
                goal: vec![0.0, 0.0],
                left: vec![1.0, 0.0],
                right: vec![2.0, 0.0],
                policy_version: 3,
                selector_version: 4,
            },
            images: Images::default(),
            oracle: Some((1.0, 2.0)),
            received: at,
        }
    }

    const S: Duration = Duration::from_secs(1);

    #[test]
    fn two_annotators_get_different_questions() {
        let t = Instant::now();
        let mut pool = Pool::new(1, 30 * S, 5 * S, None);
        pool.insert(incoming(1, t));
        pool.insert(incoming(2, t));
        assert_eq!(pool.lease("a", t).unwrap().query_id, 1);
        assert_eq!(pool.lease("b", t).unwrap().query_id, 2);
        assert!(pool.lease("c", t).is_none());
        // Asking again gives the same question back.
        let again = pool.lease("a", t + S).unwrap();
        assert_eq!((again.query_id, again.resumed), (1, true));
        assert_eq!(again.answer_s, 29.0);
    }

    #[test]
    fn a_lease_that_runs_out_is_recorded_and_returns_the_question() {
        let t = Instant::now();
        let mut pool = Pool::new(1, 30 * S, 5 * S, None);
        pool.insert(incoming(1, t));
        pool.lease("a", t).unwrap();
        assert!(pool.sweep(t + 34 * S).is_empty());
        assert!(pool.lease("b", t + 34 * S).is_none());
        let out = pool.sweep(t + 35 * S);
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].annotator.as_deref(), Some("a"));
        assert_eq!(
            pool.check(1, "a", Answer::Left, t + 35 * S).unwrap_err(),
            Refusal::LeaseRanOut
        );
        assert_eq!(pool.lease("b", t + 35 * S).unwrap().query_id, 1);
    }

    #[test]
    fn with_overlap_each_annotator_answers_once_and_only_the_first_is_published() {
        let t = Instant::now();
        let mut pool = Pool::new(2, 30 * S, 5 * S, None);
        pool.insert(incoming(1, t));
        assert_eq!(pool.lease("a", t).unwrap().query_id, 1);
        assert_eq!(pool.lease("b", t).unwrap().query_id, 1);
        assert!(pool.lease("c", t).is_none());
        assert!(pool.check(1, "a", Answer::Left, t).unwrap().publish);
        pool.record(1, "a", Answer::Left);
        assert_eq!(
            pool.check(1, "a", Answer::Left, t).unwrap_err(),
            Refusal::AlreadyAnswered
        );
        assert!(pool.lease("a", t).is_none());
        assert!(!pool.check(1, "b", Answer::Right, t).unwrap().publish);
        pool.record(1, "b", Answer::Right);
        assert!(pool.is_empty());
        assert_eq!(
            pool.check(1, "c", Answer::Left, t).unwrap_err(),
            Refusal::AnsweredByOthers
        );
    }

    #[test]
    fn an_untaken_question_expires_once_as_timed_out() {
        let t = Instant::now();
        let mut pool = Pool::new(1, 30 * S, 5 * S, Some(10 * S));
        pool.insert(incoming(7, t));
        assert!(pool.sweep(t + 9 * S).is_empty());
        let out = pool.sweep(t + 10 * S);
        assert_eq!(out.len(), 1);
        assert!(out[0].annotator.is_none());
        assert!(pool.sweep(t + 11 * S).is_empty());
        assert_eq!(
            pool.check(7, "a", Answer::Left, t).unwrap_err(),
            Refusal::Expired
        );
        assert_eq!(
            pool.check(8, "a", Answer::Left, t).unwrap_err(),
            Refusal::Unknown
        );
    }
}
