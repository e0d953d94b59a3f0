//! The durable record of every answer: `labels.sqlite` in the run directory.
//!
//! The web labeller writes it ([`Store::insert`], before it acknowledges an answer); the
//! goal-selector trainer reads the published preferences back ([`Store::comparisons`]) when it
//! restarts, or when a new run replays an old run's labels.
//!
//! WAL journal and `synchronous = FULL`: an `INSERT` returns only once the row is on disk, so
//! a label that was acknowledged (or published) survives a crash of the labeller or the
//! machine. Each insert is its own transaction (autocommit). A new database file is readable
//! and writable by its owner only (0600; SQLite gives its `-wal` and `-shm` files the same).
//!
//! States and goals are stored as JSON arrays of numbers. JSON has no NaN or infinity
//! (serde_json writes them as `null`), so a row holding one is refused at write; and a row that
//! does not read back as a preference to train on (a `null` an older version wrote, states of
//! different or no dimensions, text that is not such an array) is skipped with a warning, so
//! one bad row never stops a restarted trainer or a replay from reading the others.

use anyhow::{bail, Context, Result};
use huge_protocol::Answer;
use rusqlite::types::Value;
use rusqlite::{params, Connection, OptionalExtension};
use std::cell::Cell;
use std::path::Path;
use std::time::Duration;

/// The schema (version 1). One row per answer an annotator gave, per lease that ran out, and
/// per question that expired without anyone taking it (annotator NULL).
pub const SCHEMA: &str = "
CREATE TABLE IF NOT EXISTS labels (
    id               INTEGER PRIMARY KEY AUTOINCREMENT,
    query_id         INTEGER NOT NULL,
    answer           TEXT    NOT NULL
                     CHECK (answer IN ('left', 'right', 'dont_know', 'timed_out')),
    annotator        TEXT,
    response_s       REAL,
    goal             TEXT    NOT NULL,
    left_state       TEXT    NOT NULL,
    right_state      TEXT    NOT NULL,
    policy_version   INTEGER NOT NULL,
    selector_version INTEGER NOT NULL,
    oracle_left      REAL,
    oracle_right     REAL,
    oracle_agrees    INTEGER,
    published        INTEGER NOT NULL CHECK (published IN (0, 1)),
    run_id           TEXT    NOT NULL,
    created_unix     REAL    NOT NULL
);
CREATE INDEX IF NOT EXISTS labels_by_query ON labels (run_id, query_id);
CREATE INDEX IF NOT EXISTS labels_by_annotator ON labels (annotator);
PRAGMA user_version = 1;
";

/// The database file's name inside a run directory.
pub const DB_FILE: &str = "labels.sqlite";

/// The word stored (and exported) for an answer: four different values.
pub fn answer_name(answer: Answer) -> &'static str {
    match answer {
        Answer::Left => "left",
        Answer::Right => "right",
        Answer::DontKnow => "dont_know",
        Answer::TimedOut => "timed_out",
    }
}

/// The inverse of [`answer_name`].
pub fn parse_answer(word: &str) -> Option<Answer> {
    match word {
        "left" => Some(Answer::Left),
        "right" => Some(Answer::Right),
        "dont_know" => Some(Answer::DontKnow),
        "timed_out" => Some(Answer::TimedOut),
        _ => None,
    }
}

/// What the oracle would answer: the state with the smaller true distance, none on a tie.
pub fn oracle_answer(oracle_left: f32, oracle_right: f32) -> Option<Answer> {
    if oracle_left < oracle_right {
        Some(Answer::Left)
    } else if oracle_right < oracle_left {
        Some(Answer::Right)
    } else {
        None
    }
}

/// One row to store.
#[derive(Clone, Debug, PartialEq)]
pub struct LabelRecord {
    pub query_id: u64,
    pub answer: Answer,
    /// None: nobody took the question before it expired.
    pub annotator: Option<String>,
    /// Seconds from handing the question out to the answer (or to the lease's end).
    pub response_s: Option<f64>,
    pub goal: Vec<f32>,
    pub left: Vec<f32>,
    pub right: Vec<f32>,
    pub policy_version: u64,
    pub selector_version: u64,
    /// The oracle's distances of the left and right states to the goal (simulation only).
    pub oracle: Option<(f32, f32)>,
    /// True for the one answer per question that was sent to the goal-selector trainer.
    pub published: bool,
    /// The run's iceoryx2 namespace (query ids restart with a restarted selector).
    pub run_id: String,
}

impl LabelRecord {
    /// Why the row cannot be stored, if it cannot: a state or goal that is empty, holds a
    /// non-finite value, or (for the states) differs in length from the other.
    fn refusal(&self) -> Option<String> {
        [
            ("goal", &self.goal),
            ("left state", &self.left),
            ("right state", &self.right),
        ]
        .into_iter()
        .find_map(|(what, values)| bad_values(what, values))
        .or_else(|| {
            (self.left.len() != self.right.len()).then(|| {
                format!(
                    "its left state has {} values and its right state {}",
                    self.left.len(),
                    self.right.len()
                )
            })
        })
    }

    /// True/false when a left/right answer agrees with the oracle; None otherwise.
    pub fn oracle_agrees(&self) -> Option<bool> {
        let (l, r) = self.oracle?;
        match self.answer {
            Answer::Left | Answer::Right => Some(oracle_answer(l, r) == Some(self.answer)),
            Answer::DontKnow | Answer::TimedOut => None,
        }
    }
}

/// What is wrong with a state or goal, if anything: empty, or a value that is not finite.
fn bad_values(what: &str, values: &[f32]) -> Option<String> {
    if values.is_empty() {
        return Some(format!("its {what} is empty"));
    }
    values
        .iter()
        .position(|v| !v.is_finite())
        .map(|i| format!("its {what} holds {} at index {i}", values[i]))
}

/// The dimensions a reader expects of the rows it reads (see [`Store::comparisons_of_shape`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shape {
    pub state_dim: usize,
    pub goal_dim: usize,
}

pub struct Store {
    conn: Connection,
    /// Bad rows up to this id were already reported: a reader that reads from its last good
    /// row on would otherwise warn about a bad row after it at every read.
    warned_through: Cell<i64>,
}

fn now_unix() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

/// Creates an empty file at `path`, readable and writable by its owner only, unless one is
/// there. SQLite would create it with the umask's permissions (usually 0644).
fn create_private(path: &Path) -> Result<()> {
    use std::os::unix::fs::OpenOptionsExt;
    match std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .open(path)
    {
        Ok(_) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => Ok(()),
        Err(e) => Err(e).with_context(|| format!("creating the label database {}", path.display())),
    }
}

fn open_connection(path: &Path) -> Result<Connection> {
    create_private(path)?;
    let conn = Connection::open(path)
        .with_context(|| format!("opening the label database {}", path.display()))?;
    conn.busy_timeout(Duration::from_secs(5))?;
    let mode: String = conn.query_row("PRAGMA journal_mode = WAL", [], |r| r.get(0))?;
    if !mode.eq_ignore_ascii_case("wal") {
        bail!(
            "{}: could not switch to WAL (journal_mode is {mode})",
            path.display()
        );
    }
    conn.execute_batch("PRAGMA synchronous = FULL;")?;
    Ok(conn)
}

impl Store {
    /// Opens (or creates) the database at `path`: WAL, `synchronous = FULL`, the schema.
    pub fn open(path: &Path) -> Result<Store> {
        let conn = open_connection(path)?;
        conn.execute_batch(SCHEMA)
            .with_context(|| format!("creating the schema in {}", path.display()))?;
        Ok(Store {
            conn,
            warned_through: Cell::new(0),
        })
    }

    /// Stores one row and returns its id once it is committed to disk. A row whose goal or
    /// states are empty, differ in length (left and right) or hold NaN or an infinity is
    /// refused: JSON would store the value as `null`, which reads back as no number.
    pub fn insert(&self, r: &LabelRecord) -> Result<i64> {
        if let Some(why) = r.refusal() {
            bail!(
                "refusing to store the label for query {}: {why}",
                r.query_id
            );
        }
        let json = |v: &[f32]| serde_json::to_string(v).expect("floats serialize");
        self.conn
            .execute(
                "INSERT INTO labels (query_id, answer, annotator, response_s, goal, left_state,
                     right_state, policy_version, selector_version, oracle_left, oracle_right,
                     oracle_agrees, published, run_id, created_unix)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15)",
                params![
                    r.query_id as i64,
                    answer_name(r.answer),
                    r.annotator,
                    r.response_s,
                    json(&r.goal),
                    json(&r.left),
                    json(&r.right),
                    r.policy_version as i64,
                    r.selector_version as i64,
                    r.oracle.map(|o| o.0 as f64),
                    r.oracle.map(|o| o.1 as f64),
                    r.oracle_agrees(),
                    r.published,
                    r.run_id,
                    now_unix(),
                ],
            )
            .context("storing a label")?;
        Ok(self.conn.last_insert_rowid())
    }

    /// Rows stored, of every kind.
    pub fn count(&self) -> Result<u64> {
        let n: i64 = self
            .conn
            .query_row("SELECT COUNT(*) FROM labels", [], |r| r.get(0))?;
        Ok(n as u64)
    }

    /// Rows that were sent to the selector trainer.
    pub fn published_count(&self) -> Result<u64> {
        let n: i64 =
            self.conn
                .query_row("SELECT COUNT(*) FROM labels WHERE published = 1", [], |r| {
                    r.get(0)
                })?;
        Ok(n as u64)
    }

    /// Answers (left, right, don't know) `annotator` gave, over every session.
    pub fn annotator_count(&self, annotator: &str) -> Result<u64> {
        let n: i64 = self.conn.query_row(
            "SELECT COUNT(*) FROM labels WHERE annotator = ?1 AND answer != 'timed_out'",
            [annotator],
            |r| r.get(0),
        )?;
        Ok(n as u64)
    }

    /// The preferences that reached the goal-selector trainer (published `left`/`right` rows),
    /// oldest first: what a restarted trainer, or a run replaying these labels, trains on.
    /// Rows of other runs are included (a replay reads another run's database) unless
    /// `run_id` names one; only rows after row `after_row` (0: all), so a reader can follow
    /// the database as it grows. A row that does not decode to finite states of one length and
    /// a goal is skipped with a warning (once per row and `Store`).
    pub fn comparisons(
        &self,
        run_id: Option<&str>,
        after_row: i64,
    ) -> Result<Vec<StoredComparison>> {
        self.comparisons_of_shape(run_id, after_row, None)
    }

    /// As [`Store::comparisons`], skipping (with a warning) also the rows whose states or goal
    /// are not of `shape`: a replay of a database of another environment.
    pub fn comparisons_of_shape(
        &self,
        run_id: Option<&str>,
        after_row: i64,
        shape: Option<Shape>,
    ) -> Result<Vec<StoredComparison>> {
        let mut stmt = self.conn.prepare(
            "SELECT id, query_id, answer, goal, left_state, right_state FROM labels
             WHERE published = 1 AND answer IN ('left', 'right')
               AND (?1 IS NULL OR run_id = ?1) AND id > ?2
             ORDER BY id",
        )?;
        let rows = stmt.query_map(params![run_id, after_row], comparison_columns)?;
        let mut out = Vec::new();
        for row in rows {
            let (id, query_id, answer, goal, left, right) = row.context("reading the labels")?;
            match decode_comparison(id, query_id, answer, goal, left, right, shape) {
                Ok(c) => out.push(c),
                Err(why) => self.skip(id, &why),
            }
        }
        Ok(out)
    }

    /// Reports a row a read skips, unless this store reported it already.
    fn skip(&self, row: i64, why: &str) {
        if row > self.warned_through.get() {
            tracing::warn!(row, "label database: skipping row {row}: {why}");
            self.warned_through.set(row);
        }
    }

    /// The first stored answer of run `run_id` to each of `query_ids` that has one: what a
    /// trainer looks up for the queries whose answer never arrived (a labeller that stored
    /// an answer and died before it was sent). A row that does not decode is skipped.
    pub fn answers_to(&self, run_id: &str, query_ids: &[u64]) -> Result<Vec<StoredAnswer>> {
        let mut stmt = self.conn.prepare(
            "SELECT id, query_id, answer, goal, left_state, right_state FROM labels
             WHERE run_id = ?1 AND query_id = ?2 ORDER BY id LIMIT 1",
        )?;
        let mut out = Vec::new();
        for &query_id in query_ids {
            let row = stmt
                .query_row(params![run_id, query_id as i64], comparison_columns)
                .optional()
                .context("reading the labels")?;
            let Some((id, qid, answer, goal, left, right)) = row else {
                continue;
            };
            let word = match &answer {
                Value::Text(a) => parse_answer(a),
                _ => None,
            };
            let Some(word) = word else {
                self.skip(id, &format!("its answer is {answer:?}"));
                continue;
            };
            let comparison = match word {
                Answer::Left | Answer::Right => {
                    match decode_comparison(id, qid, answer, goal, left, right, None) {
                        Ok(c) => Some(c),
                        Err(why) => {
                            self.skip(id, &why);
                            continue;
                        }
                    }
                }
                Answer::DontKnow | Answer::TimedOut => None,
            };
            out.push(StoredAnswer {
                query_id,
                answer: word,
                comparison,
            });
        }
        Ok(out)
    }

    /// The row with id `id`, for tests and tools.
    pub fn get(&self, id: i64) -> Result<Option<StoredLabel>> {
        Ok(self
            .conn
            .query_row(&format!("{SELECT} WHERE id = ?1"), [id], read_row)
            .optional()?)
    }

    /// Every row, oldest first. A row whose columns do not hold the types of the schema
    /// (written by another tool) is skipped with a warning.
    pub fn all(&self) -> Result<Vec<StoredLabel>> {
        let mut stmt = self.conn.prepare(&format!("{SELECT} ORDER BY id"))?;
        let rows = stmt.query_map([], |r| Ok((r.get::<_, i64>(0)?, read_row(r))))?;
        let mut out = Vec::new();
        for row in rows {
            match row.context("reading the labels")? {
                (_, Ok(label)) => out.push(label),
                (id, Err(e)) => self.skip(id, &e.to_string()),
            }
        }
        Ok(out)
    }
}

/// A row of [`Store::comparisons`] as a preference, or why it is none.
fn decode_comparison(
    id: i64,
    query_id: Value,
    answer: Value,
    goal: Value,
    left: Value,
    right: Value,
    shape: Option<Shape>,
) -> std::result::Result<StoredComparison, String> {
    let Value::Integer(query_id) = query_id else {
        return Err(format!("its query id is {query_id:?}, not an integer"));
    };
    let left_closer = match answer {
        Value::Text(a) if a == "left" => true,
        Value::Text(a) if a == "right" => false,
        other => return Err(format!("its answer is {other:?}, not left or right")),
    };
    let goal = decode_values("goal", goal)?;
    let left = decode_values("left state", left)?;
    let right = decode_values("right state", right)?;
    if left.len() != right.len() {
        return Err(format!(
            "its left state has {} values and its right state {}",
            left.len(),
            right.len()
        ));
    }
    if let Some(shape) = shape {
        if (left.len(), goal.len()) != (shape.state_dim, shape.goal_dim) {
            return Err(format!(
                "its states have {} values and its goal {}, not {} and {}",
                left.len(),
                goal.len(),
                shape.state_dim,
                shape.goal_dim
            ));
        }
    }
    Ok(StoredComparison {
        row: id,
        query_id: query_id as u64,
        goal,
        left,
        right,
        left_closer,
    })
}

/// A stored state or goal: a non-empty JSON array of numbers that are finite as `f32`.
fn decode_values(what: &str, stored: Value) -> std::result::Result<Vec<f32>, String> {
    let Value::Text(text) = stored else {
        return Err(format!("its {what} is {stored:?}, not JSON text"));
    };
    // Options, so that a `null` (how serde_json writes NaN and infinities) says so.
    let values: Vec<Option<f32>> = serde_json::from_str(&text)
        .map_err(|e| format!("its {what} is not a list of numbers ({e}): {text}"))?;
    if let Some(i) = values.iter().position(Option::is_none) {
        return Err(format!(
            "its {what} holds null at index {i}, a NaN or infinity when it was written"
        ));
    }
    let values: Vec<f32> = values.into_iter().flatten().collect();
    bad_values(what, &values).map_or(Ok(values), Err)
}

const SELECT: &str = "SELECT id, query_id, answer, annotator, response_s, goal, left_state,
    right_state, policy_version, selector_version, oracle_left, oracle_right, oracle_agrees,
    published, run_id, created_unix FROM labels";

/// A stored preference, ready to train on.
#[derive(Clone, Debug, PartialEq)]
pub struct StoredComparison {
    /// The database row (see `after_row` of [`Store::comparisons`]).
    pub row: i64,
    pub query_id: u64,
    pub goal: Vec<f32>,
    pub left: Vec<f32>,
    pub right: Vec<f32>,
    pub left_closer: bool,
}

/// A stored answer to one query ([`Store::answers_to`]); a preference has its comparison.
#[derive(Clone, Debug, PartialEq)]
pub struct StoredAnswer {
    pub query_id: u64,
    pub answer: Answer,
    pub comparison: Option<StoredComparison>,
}

/// A row as read back (the states stay JSON text, as stored).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct StoredLabel {
    pub id: i64,
    pub query_id: u64,
    pub answer: String,
    pub annotator: Option<String>,
    pub response_s: Option<f64>,
    #[serde(serialize_with = "raw_json")]
    pub goal: String,
    #[serde(serialize_with = "raw_json")]
    pub left_state: String,
    #[serde(serialize_with = "raw_json")]
    pub right_state: String,
    pub policy_version: u64,
    pub selector_version: u64,
    pub oracle_left: Option<f64>,
    pub oracle_right: Option<f64>,
    pub oracle_agrees: Option<bool>,
    pub published: bool,
    pub run_id: String,
    pub created_unix: f64,
}

fn raw_json<S: serde::Serializer>(text: &str, s: S) -> Result<S::Ok, S::Error> {
    use serde::Serialize;
    let value: serde_json::Value =
        serde_json::from_str(text).unwrap_or_else(|_| serde_json::Value::String(text.to_owned()));
    value.serialize(s)
}

fn read_row(r: &rusqlite::Row<'_>) -> rusqlite::Result<StoredLabel> {
    Ok(StoredLabel {
        id: r.get(0)?,
        query_id: r.get::<_, i64>(1)? as u64,
        answer: r.get(2)?,
        annotator: r.get(3)?,
        response_s: r.get(4)?,
        goal: r.get(5)?,
        left_state: r.get(6)?,
        right_state: r.get(7)?,
        policy_version: r.get::<_, i64>(8)? as u64,
        selector_version: r.get::<_, i64>(9)? as u64,
        oracle_left: r.get(10)?,
        oracle_right: r.get(11)?,
        oracle_agrees: r.get(12)?,
        published: r.get(13)?,
        run_id: r.get(14)?,
        created_unix: r.get(15)?,
    })
}

/// Export formats of [`export`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ExportFormat {
    Csv,
    Json,
}

impl std::str::FromStr for ExportFormat {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "csv" => Ok(ExportFormat::Csv),
            "json" => Ok(ExportFormat::Json),
            other => Err(format!(
                "unknown export format `{other}`: expected csv or json"
            )),
        }
    }
}

/// The CSV columns of [`export`], in order.
pub const CSV_HEADER: &str = "id,query_id,answer,annotator,response_s,policy_version,\
selector_version,oracle_left,oracle_right,oracle_agrees,published,run_id,created_unix,goal,\
left_state,right_state";

fn csv_field(text: &str) -> String {
    if text.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", text.replace('"', "\"\""))
    } else {
        text.to_owned()
    }
}

fn opt<T: ToString>(v: &Option<T>) -> String {
    v.as_ref().map(|v| v.to_string()).unwrap_or_default()
}

/// Every stored row as CSV ([`CSV_HEADER`]; empty fields for NULL; states as JSON arrays) or
/// as a JSON array of objects.
pub fn export_rows(rows: &[StoredLabel], format: ExportFormat) -> String {
    match format {
        ExportFormat::Json => serde_json::to_string_pretty(rows).expect("rows serialize"),
        ExportFormat::Csv => {
            let mut out = String::from(CSV_HEADER);
            out.push('\n');
            for r in rows {
                let fields = [
                    r.id.to_string(),
                    r.query_id.to_string(),
                    r.answer.clone(),
                    opt(&r.annotator),
                    opt(&r.response_s),
                    r.policy_version.to_string(),
                    r.selector_version.to_string(),
                    opt(&r.oracle_left),
                    opt(&r.oracle_right),
                    opt(&r.oracle_agrees.map(|b| b as u8)),
                    (r.published as u8).to_string(),
                    r.run_id.clone(),
                    r.created_unix.to_string(),
                    r.goal.clone(),
                    r.left_state.clone(),
                    r.right_state.clone(),
                ];
                let line: Vec<String> = fields.iter().map(|f| csv_field(f)).collect();
                out.push_str(&line.join(","));
                out.push('\n');
            }
            out
        }
    }
}

/// Every label stored in the database at `db_path`, as CSV or JSON (see [`export_rows`]).
/// Safe while a labeller is writing (WAL readers do not block the writer).
pub fn export(db_path: &Path, format: ExportFormat) -> Result<String> {
    if !db_path.exists() {
        bail!("no label database at {}", db_path.display());
    }
    let store = Store::open(db_path)?;
    Ok(export_rows(&store.all()?, format))
}

/// The columns `id, query_id, answer, goal, left_state, right_state` of a label row, each
/// as SQLite holds it: a value of an unexpected type is this row's problem, decided by
/// `decode_comparison`, not an error of the whole read.
type ComparisonColumns = (i64, Value, Value, Value, Value, Value);

fn comparison_columns(r: &rusqlite::Row) -> rusqlite::Result<ComparisonColumns> {
    Ok((
        r.get(0)?,
        r.get(1)?,
        r.get(2)?,
        r.get(3)?,
        r.get(4)?,
        r.get(5)?,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(query_id: u64, answer: Answer, published: bool) -> LabelRecord {
        LabelRecord {
            query_id,
            answer,
            annotator: Some("alice".into()),
            response_s: Some(1.5),
            goal: vec![0.5, -0.5],
            left: vec![0.1, 0.2],
            right: vec![0.3, 0.4],
            policy_version: 7,
            selector_version: 3,
            oracle: Some((0.2, 0.9)),
            published,
            run_id: "run-a".into(),
        }
    }

    #[test]
    fn a_stored_label_is_there_after_the_database_is_reopened() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(DB_FILE);
        let id = Store::open(&path)
            .unwrap()
            .insert(&record(1, Answer::Left, true))
            .unwrap();
        let store = Store::open(&path).unwrap();
        let row = store.get(id).unwrap().expect("the row survives");
        assert_eq!(row.answer, "left");
        assert_eq!(row.annotator.as_deref(), Some("alice"));
        assert_eq!(row.oracle_agrees, Some(true));
        assert_eq!((row.policy_version, row.selector_version), (7, 3));
    }

    #[test]
    fn the_four_answers_are_stored_as_four_different_words() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(&dir.path().join(DB_FILE)).unwrap();
        for (i, a) in [
            Answer::Left,
            Answer::Right,
            Answer::DontKnow,
            Answer::TimedOut,
        ]
        .into_iter()
        .enumerate()
        {
            store.insert(&record(i as u64, a, true)).unwrap();
        }
        let words: Vec<String> = store.all().unwrap().into_iter().map(|r| r.answer).collect();
        assert_eq!(words, ["left", "right", "dont_know", "timed_out"]);
        assert_eq!(
            store.annotator_count("alice").unwrap(),
            3,
            "a timeout is not an answer"
        );
    }

    #[test]
    fn the_first_stored_answer_to_each_asked_query_of_the_run_is_found_published_or_not() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(&dir.path().join(DB_FILE)).unwrap();
        store.insert(&record(1, Answer::Left, false)).unwrap();
        store.insert(&record(1, Answer::Right, true)).unwrap();
        store.insert(&record(2, Answer::DontKnow, true)).unwrap();
        let mut other_run = record(3, Answer::Left, true);
        other_run.run_id = "run-b".into();
        store.insert(&other_run).unwrap();
        let found = store.answers_to("run-a", &[1, 2, 3, 4]).unwrap();
        let answers: Vec<(u64, Answer)> = found.iter().map(|a| (a.query_id, a.answer)).collect();
        assert_eq!(answers, [(1, Answer::Left), (2, Answer::DontKnow)]);
        let c = found[0]
            .comparison
            .as_ref()
            .expect("a preference has its comparison");
        assert_eq!((c.left.as_slice(), c.left_closer), (&[0.1, 0.2][..], true));
        assert!(found[1].comparison.is_none());
    }

    #[test]
    fn only_published_preferences_come_back_as_comparisons() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(&dir.path().join(DB_FILE)).unwrap();
        store.insert(&record(1, Answer::Left, true)).unwrap();
        store.insert(&record(1, Answer::Right, false)).unwrap(); // a second annotator (overlap)
        store.insert(&record(2, Answer::DontKnow, true)).unwrap();
        store.insert(&record(3, Answer::TimedOut, true)).unwrap();
        store.insert(&record(4, Answer::Right, true)).unwrap();
        let c = store.comparisons(None, 0).unwrap();
        assert_eq!(c.iter().map(|c| c.query_id).collect::<Vec<_>>(), [1, 4]);
        assert!(c[0].left_closer && !c[1].left_closer);
        assert_eq!(c[0].left, [0.1, 0.2]);
        assert_eq!(c[0].goal, [0.5, -0.5]);
        assert!(store
            .comparisons(Some("another-run"), 0)
            .unwrap()
            .is_empty());
        let later = store.comparisons(Some("run-a"), c[0].row).unwrap();
        assert_eq!(later.iter().map(|c| c.query_id).collect::<Vec<_>>(), [4]);
    }

    /// A published `left` row written past [`Store::insert`]'s checks, as an older version
    /// (which stored NaN as JSON `null`) or another tool may have left it.
    fn insert_raw(
        store: &Store,
        query_id: i64,
        goal: &dyn rusqlite::ToSql,
        left: &dyn rusqlite::ToSql,
        right: &dyn rusqlite::ToSql,
    ) -> i64 {
        store
            .conn
            .execute(
                "INSERT INTO labels (query_id, answer, goal, left_state, right_state,
                     policy_version, selector_version, published, run_id, created_unix)
                 VALUES (?1, 'left', ?2, ?3, ?4, 0, 0, 1, 'run-a', 0)",
                params![query_id, goal, left, right],
            )
            .unwrap();
        store.conn.last_insert_rowid()
    }

    fn query_ids(c: &[StoredComparison]) -> Vec<u64> {
        c.iter().map(|c| c.query_id).collect()
    }

    #[test]
    fn a_state_holding_nan_or_infinity_is_refused_at_write_naming_what_is_wrong() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(&dir.path().join(DB_FILE)).unwrap();
        let mut nan_left = record(1, Answer::Left, true);
        nan_left.left = vec![0.1, f32::NAN];
        let err = format!("{:#}", store.insert(&nan_left).unwrap_err());
        assert!(
            err.contains("query 1") && err.contains("left state"),
            "{err}"
        );
        assert!(err.contains("NaN") && err.contains("index 1"), "{err}");
        let mut inf_goal = record(2, Answer::Right, true);
        inf_goal.goal = vec![f32::INFINITY, 0.0];
        let err = format!("{:#}", store.insert(&inf_goal).unwrap_err());
        assert!(err.contains("goal") && err.contains("inf"), "{err}");
        let mut neg_inf_right = record(3, Answer::DontKnow, false);
        neg_inf_right.right = vec![0.0, f32::NEG_INFINITY];
        assert!(store.insert(&neg_inf_right).is_err());
        assert_eq!(store.count().unwrap(), 0, "nothing was stored");
    }

    #[test]
    fn states_of_different_or_no_dimensions_are_refused_at_write() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(&dir.path().join(DB_FILE)).unwrap();
        let mut longer = record(1, Answer::Left, true);
        longer.right = vec![0.3, 0.4, 0.5];
        let err = format!("{:#}", store.insert(&longer).unwrap_err());
        assert!(err.contains("2") && err.contains("3"), "{err}");
        let mut no_goal = record(2, Answer::Left, true);
        no_goal.goal.clear();
        assert!(store.insert(&no_goal).is_err());
        assert_eq!(store.count().unwrap(), 0);
    }

    #[test]
    fn a_row_whose_nan_state_was_stored_as_null_is_skipped_and_the_rest_are_read() {
        // Regression: serde_json writes NaN as `null`, which did not read back as a number, so
        // one such row made every read of the database fail (a restarted trainer could not
        // start, and a replay could not load any label).
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(&dir.path().join(DB_FILE)).unwrap();
        store.insert(&record(1, Answer::Left, true)).unwrap();
        insert_raw(&store, 2, &"[0.5, -0.5]", &"[null, 0.2]", &"[0.3, 0.4]");
        store.insert(&record(3, Answer::Right, true)).unwrap();
        let c = store
            .comparisons(None, 0)
            .expect("one bad row fails nothing");
        assert_eq!(query_ids(&c), [1, 3]);
    }

    #[test]
    fn a_row_of_the_wrong_dimensions_is_skipped_when_read_back() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(&dir.path().join(DB_FILE)).unwrap();
        insert_raw(&store, 1, &"[0.5, -0.5]", &"[0.1, 0.2]", &"[0.3, 0.4, 0.5]");
        insert_raw(&store, 2, &"[]", &"[0.1, 0.2]", &"[0.3, 0.4]");
        insert_raw(&store, 3, &"[0.5, -0.5]", &"[]", &"[]");
        store.insert(&record(4, Answer::Left, true)).unwrap();
        assert_eq!(query_ids(&store.comparisons(None, 0).unwrap()), [4]);
    }

    #[test]
    fn an_undecodable_row_is_skipped_when_read_back() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(&dir.path().join(DB_FILE)).unwrap();
        insert_raw(&store, 1, &"not json", &"[0.1, 0.2]", &"[0.3, 0.4]");
        insert_raw(
            &store,
            2,
            &vec![0u8, 159, 146, 150],
            &"[0.1, 0.2]",
            &"[0.3, 0.4]",
        );
        insert_raw(&store, 3, &7i64, &"[0.1, 0.2]", &"[0.3, 0.4]");
        insert_raw(&store, 4, &"[0.5, -0.5]", &"[\"a\", 0.2]", &"[0.3, 0.4]");
        // 1e39 is a JSON number but no f32: it would come back as infinity.
        insert_raw(&store, 5, &"[0.5, -0.5]", &"[1e39, 0.2]", &"[0.3, 0.4]");
        store.insert(&record(6, Answer::Right, true)).unwrap();
        assert_eq!(query_ids(&store.comparisons(None, 0).unwrap()), [6]);
    }

    #[test]
    fn listing_every_row_skips_a_row_it_cannot_read() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(&dir.path().join(DB_FILE)).unwrap();
        store.insert(&record(1, Answer::Left, true)).unwrap();
        insert_raw(&store, 2, &vec![0u8, 159], &"[0.1, 0.2]", &"[0.3, 0.4]");
        let all = store.all().expect("a bad row fails nothing");
        assert_eq!(all.iter().map(|r| r.query_id).collect::<Vec<_>>(), [1]);
    }

    #[test]
    fn rows_of_another_shape_than_asked_for_are_skipped() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(&dir.path().join(DB_FILE)).unwrap();
        store.insert(&record(1, Answer::Left, true)).unwrap();
        let mut wide = record(2, Answer::Left, true);
        (wide.left, wide.right) = (vec![0.0; 3], vec![1.0; 3]);
        store.insert(&wide).unwrap();
        let shape = |state_dim, goal_dim| {
            Some(Shape {
                state_dim,
                goal_dim,
            })
        };
        let read = |s| query_ids(&store.comparisons_of_shape(None, 0, s).unwrap());
        assert_eq!(read(shape(2, 2)), [1]);
        assert_eq!(read(shape(3, 2)), [2]);
        assert!(read(shape(2, 3)).is_empty());
        assert_eq!(read(None), [1, 2]);
    }

    /// Counts the warnings logged while it is the default subscriber.
    #[derive(Default)]
    struct Warnings(std::sync::Mutex<Vec<String>>);

    impl tracing::Subscriber for Warnings {
        fn enabled(&self, _: &tracing::Metadata<'_>) -> bool {
            true
        }
        fn new_span(&self, _: &tracing::span::Attributes<'_>) -> tracing::span::Id {
            tracing::span::Id::from_u64(1)
        }
        fn record(&self, _: &tracing::span::Id, _: &tracing::span::Record<'_>) {}
        fn record_follows_from(&self, _: &tracing::span::Id, _: &tracing::span::Id) {}
        fn event(&self, event: &tracing::Event<'_>) {
            struct Text(String);
            impl tracing::field::Visit for Text {
                fn record_debug(&mut self, f: &tracing::field::Field, v: &dyn std::fmt::Debug) {
                    self.0 += &format!("{}={v:?} ", f.name());
                }
            }
            if *event.metadata().level() == tracing::Level::WARN {
                let mut text = Text(String::new());
                event.record(&mut text);
                self.0.lock().unwrap().push(text.0);
            }
        }
        fn enter(&self, _: &tracing::span::Id) {}
        fn exit(&self, _: &tracing::span::Id) {}
    }

    #[test]
    fn a_skipped_row_is_reported_as_a_warning_once_per_store() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(&dir.path().join(DB_FILE)).unwrap();
        let bad = insert_raw(&store, 9, &"[0.5, -0.5]", &"[null, 0.2]", &"[0.3, 0.4]");
        let warnings = std::sync::Arc::new(Warnings::default());
        tracing::subscriber::with_default(warnings.clone(), || {
            // The trainer reads from the last good row on: a bad last row is read again.
            store.comparisons(None, 0).unwrap();
            store.comparisons(None, 0).unwrap();
        });
        let logged = warnings.0.lock().unwrap();
        assert_eq!(logged.len(), 1, "{logged:?}");
        assert!(logged[0].contains(&format!("row={bad}")), "{logged:?}");
        assert!(logged[0].contains("left state"), "{logged:?}");
    }

    #[test]
    fn the_database_is_created_readable_and_writable_by_its_owner_only() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(DB_FILE);
        let store = Store::open(&path).unwrap();
        store.insert(&record(1, Answer::Left, true)).unwrap();
        let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode(&path), 0o600, "{:o}", mode(&path));
        // SQLite gives its write-ahead log the database's permissions.
        let wal = dir.path().join(format!("{DB_FILE}-wal"));
        assert_eq!(mode(&wal), 0o600, "{:o}", mode(&wal));
    }
}
