//! `--collect` on run directories made by hand: the numbers of results.csv and results.md.

mod common;

use std::path::Path;

use common::{run, Repo};
use huge_experiment::{Mode, CELL_DONE, RESULTS_CSV, RESULTS_HEADER, RESULTS_MD};
use huge_report::{MetricsRow, MetricsWriter, Summary};

const GRID: &str = r#"
name = "hand"
description = "Cells written by hand."
seeds = [1, 2, 3]

[[benchmark]]
config = "configs/four_rooms.toml"
budget = 1000

[[method]]
name = "a"
set = ["run.algorithm=huge"]

[[method]]
name = "b"
set = ["run.algorithm=gcsl"]
"#;

fn row(timesteps: u64, labels: u64, success: f32, distance: f32) -> MetricsRow {
    MetricsRow {
        timesteps,
        episodes: timesteps / 20,
        labels,
        eval_success: success,
        eval_distance: distance,
        robust_success: success,
        robust_distance: distance,
        wall_s: timesteps as f64 / 100.0,
    }
}

/// A run directory: metrics from `rows` (robust success equal to the paper's), a summary from
/// them (solved at the second of two consecutive evaluations with success >= 0.9), and the
/// marker when `done`.
fn cell(dir: &Path, rows: &[MetricsRow], done: bool) {
    let mut metrics = MetricsWriter::create(dir).unwrap();
    for r in rows {
        metrics.append(r).unwrap();
    }
    let mut summary = Summary::from_rows("hand", "four_rooms", "huge", 0, rows, 0.9);
    summary.wall_s = 12.0;
    // Cells visited: one per ten env steps of the last row (none counted without a row).
    summary.visited_cells = rows.last().map(|r| r.timesteps / 10);
    summary.write(dir).unwrap();
    if done {
        std::fs::write(dir.join(CELL_DONE), "").unwrap();
    }
}

/// Records in a cell's summary the code its binary was built from, as `huge run` does.
fn built_from(dir: &Path, version: &str) {
    let path = dir.join("summary.json");
    let mut summary = Summary::read(&path).unwrap();
    summary.code_version = Some(version.to_owned());
    summary.write(dir).unwrap();
}

#[test]
fn results_csv_and_md_hold_the_numbers_of_the_run_directories() {
    let repo = Repo::new();
    let file = repo.experiment("hand", GRID);
    let out = repo.out("hand");
    let dir = |m: &str, s: u64| out.join("four_rooms").join(m).join(format!("s{s}"));
    // a: seeds 1 and 2 solved (at 200 steps with 20 labels, at 1000 with 90), seed 3 not.
    cell(
        &dir("a", 1),
        &[
            row(0, 0, 0.0, 1.0),
            row(100, 10, 1.0, 0.05),
            row(200, 20, 0.95, 0.1),
            row(1000, 99, 0.8, 0.1),
        ],
        true,
    );
    cell(
        &dir("a", 2),
        &[
            row(0, 0, 0.0, 1.0),
            row(300, 30, 0.9, 0.2),
            row(1000, 90, 1.0, 0.2),
        ],
        true,
    );
    cell(
        &dir("a", 3),
        &[
            row(0, 0, 0.0, 1.0),
            row(500, 50, 0.4, 0.4),
            row(1000, 80, 0.2, 0.6),
        ],
        true,
    );
    built_from(&dir("a", 1), "0123456789ab");
    built_from(&dir("a", 2), "0123456789ab");
    built_from(&dir("a", 3), "0123456789ab+modified");
    // b: seed 1 finished and not solved (its code not recorded); seed 2 killed halfway (no
    // marker); seed 3 never ran.
    cell(
        &dir("b", 1),
        &[row(0, 0, 0.0, 1.2), row(1000, 0, 0.0, 1.0)],
        true,
    );
    cell(&dir("b", 2), &[row(0, 0, 0.0, 1.2)], false);
    std::fs::remove_file(dir("b", 2).join("summary.json")).unwrap();

    let (result, _) = run(&repo.options(&file, Mode::Collect, 1));
    let outcome = result.unwrap();
    assert_eq!(outcome.results, 4);
    assert_eq!(
        outcome.missing,
        [
            "four_rooms/b/s2: not finished (no cell.done)",
            "four_rooms/b/s3: not run"
        ]
    );
    assert!(repo.invocations().is_empty(), "collect runs nothing");

    let csv = std::fs::read_to_string(out.join(RESULTS_CSV)).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(
        lines,
        [
            RESULTS_HEADER,
            // solved, to solved (steps, labels, wall), final d, best d, final success,
            // final robust success, steps, horizon-charged steps (50 episodes x 70), episodes,
            // labels (the last row's), wall time (the summary's), cells visited.
            "four_rooms,a,1,true,200,20,2,0.1,0.05,0.8,0.8,1000,3500,50,99,12,100,0123456789ab",
            "four_rooms,a,2,true,1000,90,10,0.2,0.2,1,1,1000,3500,50,90,12,100,0123456789ab",
            "four_rooms,a,3,false,,,,0.6,0.4,0.2,0.2,1000,3500,50,80,12,100,0123456789ab+modified",
            "four_rooms,b,1,false,,,,1,1,0,0,1000,3500,50,0,12,100,",
        ]
    );

    let md = std::fs::read_to_string(out.join(RESULTS_MD)).unwrap();
    // a: final distances 0.1, 0.2, 0.6: mean 0.3, std sqrt(((-0.2)^2 + (-0.1)^2 + 0.3^2) / 2)
    // = sqrt(0.07) = 0.2646. Best distances 0.05, 0.2, 0.4: mean 0.2167, std 0.1756. Final
    // success 0.8, 1, 0.2: mean 0.6667, std 0.4163 (robust the same). Medians over the two
    // solved seeds: (200 + 1000) / 2 = 600 steps, (20 + 90) / 2 = 55 labels, (2 + 10) / 2 = 6 s.
    assert!(
        md.contains(
            "| a | 1000 | 3500 (median) | 3 | 2 of 3 | 0.30 +- 0.26 | 0.22 +- 0.18 | 0.67 +- 0.42 | 0.67 +- 0.42 | 600 | 55 | 6 s | 100.00 +- 0.00 |"
        ),
        "{md}"
    );
    // b: one seed, so std 0; nothing solved, so no medians.
    assert!(
        md.contains("| b | 1000 | 3500 (median) | 1 (2 missing) | 0 of 1 | 1.00 +- 0.00 | 1.00 +- 0.00 | 0.00 +- 0.00 | 0.00 +- 0.00 | - | - | - | 100.00 +- 0.00 |"),
        "{md}"
    );
    assert!(
        md.starts_with("# Experiment `hand`\n\nCells written by hand.\n"),
        "{md}"
    );
    assert!(
        md.contains("## four_rooms\n\n`configs/four_rooms.toml`\n"),
        "{md}"
    );
    assert!(
        md.contains(
            "Code of the finished cells: `0123456789ab` (2 cells), `0123456789ab+modified` \
             (1 cell), not recorded (1 cell).\n"
        ),
        "{md}"
    );
    assert!(
        md.contains("- four_rooms/b/s2: not finished (no cell.done)\n- four_rooms/b/s3: not run\n"),
        "{md}"
    );

    for figure in ["curve-four_rooms.png", "solved-four_rooms.png"] {
        let png = std::fs::read(out.join(figure)).unwrap();
        assert_eq!(&png[1..4], b"PNG", "{figure}");
    }
    // The hand-made directories are untouched: collect deletes nothing.
    assert!(dir("b", 2).join("metrics.csv").is_file());
}

#[test]
fn a_finished_cell_whose_summary_is_unreadable_is_listed_as_missing_with_the_reason() {
    let repo = Repo::new();
    let file = repo.experiment("hand", GRID);
    let cell_dir = repo.out("hand").join("four_rooms/a/s1");
    cell(&cell_dir, &[row(0, 0, 0.0, 1.0)], true);
    std::fs::write(cell_dir.join("summary.json"), "{ not json").unwrap();
    let outcome = run(&repo.options(&file, Mode::Collect, 1)).0.unwrap();
    assert_eq!(outcome.results, 0);
    assert!(
        outcome.missing[0].starts_with("four_rooms/a/s1: ")
            && outcome.missing[0].contains("not a valid summary"),
        "{:?}",
        outcome.missing
    );
}
