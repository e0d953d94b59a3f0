//! A bad experiment file stops everything before anything runs, and says where it is bad.

mod common;

use common::{run, Repo};
use huge_experiment::Mode;

const GOOD: &str = r#"
name = "bad"
seeds = [1, 2]

[[benchmark]]
config = "configs/four_rooms.toml"
budget = 2000

[[method]]
name = "huge"
set = ["run.algorithm=huge"]

[[method]]
name = "gcsl"
set = ["run.algorithm=gcsl"]
"#;

/// Runs the file made from `GOOD` by `edit` in every mode; each must fail with a message
/// holding every one of `needles`, having run nothing and written nothing.
fn refused(edit: impl Fn(&str) -> String, needles: &[&str]) {
    let repo = Repo::new();
    let text = edit(GOOD);
    assert_ne!(text, GOOD, "the edit changed nothing");
    let file = repo.experiment("bad", &text);
    for mode in [Mode::Run, Mode::DryRun, Mode::PrintCommands, Mode::Collect] {
        let (result, stdout) = run(&repo.options(&file, mode, 2));
        let err = format!("{:#}", result.expect_err("a bad file must be refused"));
        assert!(
            err.contains(&file.display().to_string()),
            "{mode:?}: the file is not named: {err}"
        );
        for needle in needles {
            assert!(err.contains(needle), "{mode:?}: {needle:?} not in: {err}");
        }
        assert!(stdout.is_empty(), "{mode:?} printed {stdout}");
    }
    assert!(
        repo.invocations().is_empty(),
        "the stand-in ran: {:?}",
        repo.invocations()
    );
    assert!(!repo.root().join("runs").exists(), "something was written");
}

#[test]
fn the_good_file_runs() {
    // So that the refusals below are refusals of the edit and not of the file.
    let repo = Repo::new();
    let file = repo.experiment("bad", GOOD);
    let outcome = run(&repo.options(&file, Mode::Run, 2)).0.unwrap();
    assert_eq!(outcome.results, 4);
    assert_eq!(repo.invocations().len(), 4);
}

#[test]
fn an_unknown_key_in_a_benchmark_is_refused_naming_it() {
    refused(
        |t| t.replace("budget = 2000", "budget = 2000\nbudgett = 3000"),
        &["budgett", "benchmark"],
    );
}

#[test]
fn an_unknown_top_level_key_is_refused_naming_it() {
    refused(
        |t| t.replace("seeds = [1, 2]", "seeds = [1, 2]\njobs = 4"),
        &["jobs"],
    );
}

#[test]
fn a_missing_config_is_refused_naming_it() {
    refused(
        |t| t.replace("configs/four_rooms.toml", "configs/four_room.toml"),
        &["configs/four_room.toml", "benchmark[0].config"],
    );
}

#[test]
fn an_unknown_algorithm_in_a_method_is_refused_naming_the_config_and_the_key() {
    refused(
        |t| t.replace("run.algorithm=gcsl", "run.algorithm=nonsense"),
        &[
            "method `gcsl`",
            "four_rooms.toml",
            "run.algorithm",
            "nonsense",
        ],
    );
}

#[test]
fn an_unknown_config_key_in_an_override_is_refused_naming_it() {
    refused(
        |t| {
            t.replace(
                "budget = 2000",
                "budget = 2000\nset = [\"learner.hiden=[64, 64]\"]",
            )
        },
        &["four_rooms.toml", "learner", "hiden"],
    );
}

#[test]
fn an_override_without_a_value_is_refused() {
    refused(
        |t| {
            t.replace(
                "set = [\"run.algorithm=huge\"]",
                "set = [\"run.algorithm\"]",
            )
        },
        &["method `huge`", "run.algorithm", "KEY=VALUE"],
    );
}

#[test]
fn a_method_name_used_twice_is_refused() {
    refused(
        |t| t.replace("name = \"gcsl\"", "name = \"huge\""),
        &["method[1].name", "used twice"],
    );
}

#[test]
fn an_empty_seed_list_is_refused() {
    refused(
        |t| t.replace("seeds = [1, 2]", "seeds = []"),
        &["seeds", "empty"],
    );
}

#[test]
fn a_seed_listed_twice_is_refused() {
    refused(
        |t| t.replace("seeds = [1, 2]", "seeds = [1, 2, 1]"),
        &["seed 1 is listed twice"],
    );
}

#[test]
fn a_method_name_that_cannot_be_a_directory_is_refused() {
    refused(
        |t| t.replace("name = \"gcsl\"", "name = \"../gcsl\""),
        &["method[1].name", "directory"],
    );
}

#[test]
fn a_benchmark_named_like_the_logs_directory_is_refused() {
    refused(
        |t| t.replace("budget = 2000", "budget = 2000\nname = \"logs\""),
        &["benchmark[0].name", "`logs`"],
    );
}

#[test]
fn no_jobs_is_refused() {
    let repo = Repo::new();
    let file = repo.experiment("bad", GOOD);
    let err = format!(
        "{:#}",
        run(&repo.options(&file, Mode::Run, 0)).0.unwrap_err()
    );
    assert!(err.contains("--jobs 0"), "{err}");
    assert!(repo.invocations().is_empty());
}
