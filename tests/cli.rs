//! The `huge` binary as a user meets it: bad input fails before anything starts.

use std::process::Command;

fn huge(args: &[&str], cwd: &std::path::Path) -> (i32, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_huge"))
        .args(args)
        .current_dir(cwd)
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn paper_config() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/four_rooms.toml")
}

#[test]
fn a_bad_config_value_exits_with_an_error_naming_the_key_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let config = paper_config();
    let (code, stderr) = huge(
        &[
            "run",
            config.to_str().unwrap(),
            "--lockstep",
            "--set",
            "learner.batch_size=0",
        ],
        dir.path(),
    );
    assert_eq!(code, 2, "{stderr}");
    assert!(
        stderr.contains("learner.batch_size") && stderr.contains("four_rooms.toml"),
        "{stderr}"
    );
    assert!(
        !dir.path().join("runs").exists(),
        "a refused config must not create a run directory"
    );
}

#[test]
fn an_unknown_key_in_a_config_file_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(paper_config())
        .unwrap()
        .replace("[eval]", "[eval]\nepisodez = 3");
    let file = dir.path().join("typo.toml");
    std::fs::write(&file, text).unwrap();
    let (code, stderr) = huge(&["check", file.to_str().unwrap()], dir.path());
    assert_eq!(code, 2);
    assert!(
        stderr.contains("typo.toml") && stderr.contains("episodez"),
        "{stderr}"
    );
}

#[test]
fn a_missing_config_file_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let (code, stderr) = huge(&["check", "configs/missing.toml"], dir.path());
    assert_eq!(code, 2);
    assert!(stderr.contains("configs/missing.toml"), "{stderr}");
}

#[test]
fn the_shipped_config_checks_ok() {
    let out = Command::new(env!("CARGO_BIN_EXE_huge"))
        .args(["check", paper_config().to_str().unwrap()])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
